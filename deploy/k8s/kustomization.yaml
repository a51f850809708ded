# `kubectl apply -k deploy/k8s`: everything but the two Secrets, which hold real keys and are
# created with `kubectl create secret` (README.md). Point `images` at your registry.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/part-of: vabs
resources:
  - configmap-study.yaml
  - pvc.yaml
  - coordinator.yaml
  - workers.yaml
images:
  - name: vabs
    newName: vabs
    newTag: 0.1.0
