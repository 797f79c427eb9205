# The data directory every replica shares (job inputs and results): ReadWriteMany, e.g. NFS or CephFS.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: gesture-data
  labels: {app.kubernetes.io/name: speech-gesture-gan}
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests: {storage: 20Gi}
