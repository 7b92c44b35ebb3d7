# Who may reach what: nothing reaches a mantm pod unless allowed below. The learner's gRPC port
# takes pods of this namespace (actors, in-cluster evaluation clients, `kubectl port-forward`);
# its metrics port takes this namespace and the `monitoring` namespace (Prometheus). Add a
# namespaceSelector to `mantm-learner` for clients elsewhere.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: mantm-default-deny
spec:
  podSelector: {}
  policyTypes: ["Ingress"]
---
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: mantm-learner
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: mantm-learner
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector: {}
      ports:
        - port: grpc
          protocol: TCP
    - from:
        - podSelector: {}
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
      ports:
        - port: metrics
          protocol: TCP
