# TEMPLATE, not applied by kustomization.yaml: the coordinator's CURVE secret key and the
# allow-list of worker public keys (docs/design.md). Create the real Secret from `vabs keygen`
# output (deploy/k8s/README.md):
#   kubectl create secret generic vabs-coordinator-keys \
#     --from-file=coordinator.secret=keys/coordinator.secret \
#     --from-file=allowed_workers=keys/allowed_workers
# Mounted read-only (0400) at /etc/vabs/keys in the coordinator pod only.
apiVersion: v1
kind: Secret
metadata:
  name: vabs-coordinator-keys
  labels:
    app.kubernetes.io/name: vabs
type: Opaque
stringData:
  coordinator.secret: |
    # vabs-curve-secret-key v1
    REPLACE-WITH-keys/coordinator.secret
  allowed_workers: |
    # one worker public key (Z85) per line: the .pub lines of keys/worker*.pub
    REPLACE-WITH-keys/allowed_workers
