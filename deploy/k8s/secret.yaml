# The bearer tokens. The learner refuses to start with these placeholders (and with any token
# shorter than 16 bytes); replace them before deploying, e.g.
#   kubectl -n mantm create secret generic mantm-auth \
#     --from-literal=token=$(openssl rand -hex 32) --from-literal=eval-token=$(openssl rand -hex 32) \
#     --from-literal=dashboard-token=$(openssl rand -hex 32) \
#     --dry-run=client -o yaml > deploy/k8s/secret.yaml
# `token` is the actors' (every service); `eval-token` is for evaluation clients (Evaluation and
# reflection only: PERMISSION_DENIED on the Learner service); `dashboard-token` opens the live
# dashboard on the metrics port and nothing else (the other two open it as well).
apiVersion: v1
kind: Secret
metadata:
  name: mantm-auth
type: Opaque
stringData:
  token: replace-me-before-deploying
  eval-token: replace-me-before-deploying
  dashboard-token: replace-me-before-deploying
