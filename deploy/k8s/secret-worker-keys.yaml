# TEMPLATE, not applied by kustomization.yaml: the workers' CURVE secret key (one key pair
# shared by every worker pod) and the coordinator's public key, which workers trust.
#   kubectl create secret generic vabs-worker-keys \
#     --from-file=worker.secret=keys/worker.secret \
#     --from-file=coordinator.pub=keys/coordinator.pub
# Mounted read-only (0400) at /etc/vabs/keys in the worker pods only.
apiVersion: v1
kind: Secret
metadata:
  name: vabs-worker-keys
  labels:
    app.kubernetes.io/name: vabs
type: Opaque
stringData:
  worker.secret: |
    # vabs-curve-secret-key v1
    REPLACE-WITH-keys/worker.secret
  coordinator.pub: |
    # vabs-curve-public-key v1
    REPLACE-WITH-keys/coordinator.pub
