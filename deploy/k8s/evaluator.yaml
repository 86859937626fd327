# The evaluator: scores every new weights version on held-out scenarios and keeps the
# reports (evaluation-v<version>.json) on a persistent volume.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: runs
  labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: evaluator}
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 1Gi}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: evaluator
  labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: evaluator}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: evaluator}
  template:
    metadata:
      labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: evaluator}
    spec:
      securityContext: {runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, runAsNonRoot: true}
      containers:
        - name: evaluator
          image: capture
          args: ["evaluate", "--watch", "--episodes", "10"]
          env:
            - {name: CAPTURE_EVALUATOR_CONFIG, value: /etc/capture/actor.toml}
            - {name: CAPTURE_PARAMETERS, value: "learner:50052"}
            - {name: CAPTURE_EVALUATOR_OUT, value: /var/lib/capture/runs/evaluations}
            - {name: CAPTURE_METRICS_LISTEN, value: "0.0.0.0:9100"}
            - {name: CAPTURE_PARAMETERS_READ_TOKEN_FILE, value: /run/secrets/capture-parameters/parameters_token}
          ports:
            - {name: metrics, containerPort: 9100}
          resources:
            requests: {cpu: "1", memory: 512Mi}
          volumeMounts:
            - {name: config, mountPath: /etc/capture/actor.toml, subPath: actor.toml, readOnly: true}
            - {name: runs, mountPath: /var/lib/capture/runs}
            - {name: parameters-token, mountPath: /run/secrets/capture-parameters, readOnly: true}
      volumes:
        - name: config
          configMap: {name: capture-config}
        - name: runs
          persistentVolumeClaim: {claimName: runs}
        - name: parameters-token
          secret: {secretName: capture-parameters-token}
