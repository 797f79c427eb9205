apiVersion: v1
kind: Service
metadata:
  name: speech-gesture-gan
  labels: {app.kubernetes.io/name: speech-gesture-gan}
spec:
  selector: {app.kubernetes.io/name: speech-gesture-gan}
  ports:
    - {name: http, port: 80, targetPort: http}
