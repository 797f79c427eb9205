# Scale on CPU: inference is CPU-bound, so busy replicas are the signal.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: speech-gesture-gan
  labels: {app.kubernetes.io/name: speech-gesture-gan}
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: speech-gesture-gan}
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 70}
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
