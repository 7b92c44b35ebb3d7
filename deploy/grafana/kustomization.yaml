# The Grafana board of the learner's Prometheus metrics as a ConfigMap. Grafana's dashboard
# sidecar (kube-prometheus-stack: `grafana.sidecar.dashboards.enabled`, searching all
# namespaces or this one) loads every ConfigMap labelled `grafana_dashboard: "1"`. Without the
# sidecar, import mantm.json in Grafana (Dashboards → Import) and pick the Prometheus source.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
configMapGenerator:
  - name: mantm-grafana-dashboard
    files:
      - mantm.json
    options:
      disableNameSuffixHash: true
      labels:
        grafana_dashboard: "1"
