# The bearer token every RPC but health needs. Replace it before deploying, e.g.
#   kubectl -n mantm create secret generic mantm-auth --from-literal=token=$(openssl rand -hex 16) \
#     --dry-run=client -o yaml > deploy/k8s/secret.yaml
apiVersion: v1
kind: Secret
metadata:
  name: mantm-auth
type: Opaque
stringData:
  token: replace-me-before-deploying
