# Voluntary disruptions (node drains) leave at least one replica serving; running items are handed back.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: speech-gesture-gan
  labels: {app.kubernetes.io/name: speech-gesture-gan}
spec:
  minAvailable: 1
  selector:
    matchLabels: {app.kubernetes.io/name: speech-gesture-gan}
