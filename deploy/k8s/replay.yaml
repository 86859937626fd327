# The replay server: one pod with its snapshots on a persistent volume, so a restarted or
# rescheduled pod restores what it held. Clients reach it as replay:50051.
apiVersion: v1
kind: Service
metadata:
  name: replay
  labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: replay}
spec:
  selector: {app.kubernetes.io/name: capture, app.kubernetes.io/component: replay}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
    - {name: metrics, port: 9100, targetPort: metrics}
---
# The StatefulSet's governing service (stable pod name replay-0.replay-pods).
apiVersion: v1
kind: Service
metadata:
  name: replay-pods
  labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: replay}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: capture, app.kubernetes.io/component: replay}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: replay
  labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: replay}
spec:
  serviceName: replay-pods
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: replay}
  template:
    metadata:
      labels: {app.kubernetes.io/name: capture, app.kubernetes.io/component: replay}
    spec:
      securityContext: {runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001, runAsNonRoot: true}
      # A shutdown snapshot of a full buffer takes a while.
      terminationGracePeriodSeconds: 120
      containers:
        - name: replay
          image: capture
          args: ["replay"]
          env:
            - {name: CAPTURE_REPLAY_CONFIG, value: /etc/capture/replay.toml}
            - {name: CAPTURE_LISTEN, value: "0.0.0.0:50051"}
            - {name: CAPTURE_METRICS_LISTEN, value: "0.0.0.0:9100"}
            - {name: CAPTURE_REPLAY_WRITE_TOKEN_FILE, value: /run/secrets/capture/replay_token}
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 9100}
          # gRPC health: SERVING once the snapshot is restored.
          startupProbe:
            grpc: {port: 50051, service: capture.replay.v1.Replay}
            periodSeconds: 5
            failureThreshold: 60
          readinessProbe:
            grpc: {port: 50051, service: capture.replay.v1.Replay}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50051, service: capture.replay.v1.Replay}
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests: {cpu: "1", memory: 2Gi}
          volumeMounts:
            - {name: config, mountPath: /etc/capture/replay.toml, subPath: replay.toml, readOnly: true}
            - {name: token, mountPath: /run/secrets/capture, readOnly: true}
            - {name: snapshots, mountPath: /var/lib/capture/replay}
      volumes:
        - name: config
          configMap: {name: capture-config}
        - name: token
          secret: {secretName: capture-replay-token}
  volumeClaimTemplates:
    - metadata:
        name: snapshots
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 10Gi}
