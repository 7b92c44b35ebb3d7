# mantm on Kubernetes: one learner (Deployment + Service + PVC for checkpoints) and actors
# (Deployment scaled by replicas). Apply with `kubectl apply -k deploy/k8s`; see deploy/README.md.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: mantm
labels:
  - pairs:
      app.kubernetes.io/part-of: mantm
resources:
  - namespace.yaml
  - secret.yaml
  - learner.yaml
  - actor.yaml
  - network-policy.yaml
  - ../grafana
configMapGenerator:
  - name: mantm-config
    files:
      - train.yaml
images:
  - name: mantm
    newName: mantm
    newTag: latest
replicas:
  - name: mantm-actor
    count: 2
