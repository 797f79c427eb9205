# The service: replicas that serve /v1/gestures and run job items, sharing Redis and the data volume.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: speech-gesture-gan
  labels: {app.kubernetes.io/name: speech-gesture-gan}
spec:
  replicas: 2
  strategy:
    type: RollingUpdate
    rollingUpdate: {maxUnavailable: 0, maxSurge: 1}
  selector:
    matchLabels: {app.kubernetes.io/name: speech-gesture-gan}
  template:
    metadata:
      labels: {app.kubernetes.io/name: speech-gesture-gan}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8000"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 45  # GESTURE_SHUTDOWN_GRACE_SECONDS (30) plus margin
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: gesture
          image: speech-gesture-gan:latest
          imagePullPolicy: IfNotPresent
          ports:
            - {name: http, containerPort: 8000}
          env:
            - {name: GESTURE_JOBS_URL, value: "redis://gesture-redis:6379/0"}
            - {name: GESTURE_DATA_DIR, value: /var/lib/gesture}
            - {name: GESTURE_JOB_WORKERS, value: "1"}
            - {name: GESTURE_WORKERS, value: "2"}
            - name: GESTURE_API_KEYS
              valueFrom:
                secretKeyRef: {name: gesture-api-keys, key: keys, optional: true}
          startupProbe:  # loading the bundles takes a few seconds; no restarts meanwhile
            httpGet: {path: /health/ready, port: http}
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:  # ready = the default model is loaded and passed its checks
            httpGet: {path: /health/ready, port: http}
            periodSeconds: 5
            timeoutSeconds: 3
          livenessProbe:  # the process answers; never looks at models, so a broken bundle is no crash loop
            httpGet: {path: /health/live, port: http}
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {memory: 2Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: ["ALL"]}
          volumeMounts:
            - {name: data, mountPath: /var/lib/gesture}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: gesture-data}
        - name: tmp  # job submissions spool here: GESTURE_MAX_JOB_UPLOADS (4) x GESTURE_MAX_JOB_UPLOAD_BYTES (512 MiB)
          emptyDir: {sizeLimit: 3Gi}
