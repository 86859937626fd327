# Actors: stateless, as many as the cluster has cores for
# (`kubectl -n capture scale deployment/actor --replicas=N`). Each pod seeds itself from its
# name. They reconnect on their own when the replay server or the learner restarts.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: actor
  labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: actor}
spec:
  replicas: 2
  selector:
    matchLabels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: actor}
  template:
    metadata:
      labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: actor}
    spec:
      securityContext: {runAsUser: 10001, runAsGroup: 10001, runAsNonRoot: true}
      # Spread the actors over the nodes.
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: actor}
      containers:
        - name: actor
          image: capture
          args: ["actor"]
          env:
            - {name: CAPTURE_ACTOR_CONFIG, value: /etc/capture/actor.toml}
            - {name: CAPTURE_REPLAY, value: "replay:50051"}
            - {name: CAPTURE_PARAMETERS, value: "learner:50052"}
            - {name: CAPTURE_METRICS_LISTEN, value: "0.0.0.0:9100"}
            - {name: CAPTURE_ACTOR_SEED, value: hostname}
            - {name: CAPTURE_REPLAY_WRITE_TOKEN_FILE, value: /run/secrets/capture/replay_token}
            - {name: CAPTURE_PARAMETERS_READ_TOKEN_FILE, value: /run/secrets/capture-parameters/parameters_token}
          ports:
            - {name: metrics, containerPort: 9100}
          resources:
            # actor.toml: 4 environments on 2 threads.
            requests: {cpu: "2", memory: 512Mi}
          volumeMounts:
            - {name: config, mountPath: /etc/capture/actor.toml, subPath: actor.toml, readOnly: true}
            - {name: token, mountPath: /run/secrets/capture, readOnly: true}
            - {name: parameters-token, mountPath: /run/secrets/capture-parameters, readOnly: true}
      volumes:
        - name: config
          configMap: {name: capture-config}
        - name: token
          secret: {secretName: capture-replay-token}
        - name: parameters-token
          secret: {secretName: capture-parameters-token}
