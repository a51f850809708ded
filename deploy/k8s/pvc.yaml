# Storage (docs/design.md): the artifact store is shared by the coordinator and every worker
# (ReadWriteMany: NFS, CephFS, EFS, Filestore ...); the SQLite study file lives on the
# coordinator's own ReadWriteOnce disk (WAL needs a local filesystem, one writer).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: vabs-store
  labels:
    app.kubernetes.io/name: vabs
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 200Gi
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: vabs-coordinator-db
  labels:
    app.kubernetes.io/name: vabs
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 5Gi
