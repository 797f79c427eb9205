# Redis for the job store and queue: one pod with an append-only file on a volume.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: gesture-redis
  labels: {app.kubernetes.io/name: gesture-redis, app.kubernetes.io/part-of: speech-gesture-gan}
spec:
  serviceName: gesture-redis
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: gesture-redis}
  template:
    metadata:
      labels: {app.kubernetes.io/name: gesture-redis, app.kubernetes.io/part-of: speech-gesture-gan}
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 999, fsGroup: 999}
      containers:
        - name: redis
          image: redis:7-alpine
          args: ["redis-server", "--appendonly", "yes"]
          ports:
            - {name: redis, containerPort: 6379}
          readinessProbe:
            exec: {command: ["redis-cli", "ping"]}
            periodSeconds: 5
          livenessProbe:
            tcpSocket: {port: redis}
            periodSeconds: 10
          resources:
            requests: {cpu: 100m, memory: 128Mi}
            limits: {memory: 512Mi}
          volumeMounts:
            - {name: data, mountPath: /data}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests: {storage: 1Gi}
---
apiVersion: v1
kind: Service
metadata:
  name: gesture-redis
  labels: {app.kubernetes.io/name: gesture-redis, app.kubernetes.io/part-of: speech-gesture-gan}
spec:
  selector: {app.kubernetes.io/name: gesture-redis}
  ports:
    - {name: redis, port: 6379, targetPort: redis}
