# The learner and its parameters service (learner:50052), checkpoints on a persistent volume.
# On a GPU node: build the image with `--features cuda` on capture-agent, then uncomment the
# nodeSelector and the GPU limit below.
apiVersion: v1
kind: Service
metadata:
  name: learner
  labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: learner}
spec:
  selector: {app.kubernetes.io/name: capture, app.kubernetes.io/component: learner}
  ports:
    - {name: grpc, port: 50052, targetPort: grpc}
    - {name: metrics, port: 9100, targetPort: metrics}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: learner-checkpoints
  labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: learner}
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 1Gi}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: learner
  labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: learner}
spec:
  replicas: 1
  # One learner at a time: the old pod releases the checkpoint volume before the new one starts.
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: learner}
  template:
    metadata:
      labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: learner}
    spec:
      securityContext: {runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, runAsNonRoot: true}
      terminationGracePeriodSeconds: 60
      # nodeSelector: {nvidia.com/gpu.present: "true"}
      containers:
        - name: learner
          image: capture
          args: ["learner"]
          env:
            - {name: CAPTURE_LEARNER_CONFIG, value: /etc/capture/learner.toml}
            - {name: CAPTURE_LISTEN, value: "0.0.0.0:50052"}
            - {name: CAPTURE_METRICS_LISTEN, value: "0.0.0.0:9100"}
            - {name: CAPTURE_REPLAY, value: "replay:50051"}
            - {name: CAPTURE_REPLAY_READ_TOKEN_FILE, value: /run/secrets/capture/replay_token}
            # `[parameters_auth]` write token: actors and the evaluator read weights with it.
            - {name: CAPTURE_PARAMETERS_WRITE_TOKEN_FILE, value: /run/secrets/capture-parameters/parameters_token}
          ports:
            - {name: grpc, containerPort: 50052}
            - {name: metrics, containerPort: 9100}
          readinessProbe:
            grpc: {port: 50052, service: capture.learner.v1.Parameters}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50052, service: capture.learner.v1.Parameters}
            initialDelaySeconds: 30
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests: {cpu: "2", memory: 2Gi}
            # limits: {nvidia.com/gpu: 1}
          volumeMounts:
            - {name: config, mountPath: /etc/capture/learner.toml, subPath: learner.toml, readOnly: true}
            - {name: token, mountPath: /run/secrets/capture, readOnly: true}
            - {name: parameters-token, mountPath: /run/secrets/capture-parameters, readOnly: true}
            - {name: checkpoints, mountPath: /var/lib/capture/checkpoints}
      volumes:
        - name: config
          configMap: {name: capture-config}
        - name: token
          secret: {secretName: capture-replay-token}
        - name: parameters-token
          secret: {secretName: capture-parameters-token}
        - name: checkpoints
          persistentVolumeClaim: {claimName: learner-checkpoints}
