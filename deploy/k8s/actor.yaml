# Actors: each pod steps `--envs` episodes in parallel on the learner's latest weights and
# streams them back. Scale with `kubectl -n mantm scale deployment/mantm-actor --replicas=N`.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mantm-actor
  labels:
    app.kubernetes.io/name: mantm-actor
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: mantm-actor
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mantm-actor
    spec:
      terminationGracePeriodSeconds: 10
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: actor
          image: mantm
          imagePullPolicy: IfNotPresent
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          command: ["mantm-actor"]
          args:
            - --learner
            - http://mantm-learner:50051
            - --envs
            - "2"
            - --agents
            - 2,3,4
            - --horizon
            - "300"
            - --maps
            - bundled
          env:
            - name: MANTM_AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: mantm-auth
                  key: token
            - name: MANTM_ACTOR_ID
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: MANTM_LOG_JSON
              value: "true"
          resources:
            requests:
              cpu: "2"
              memory: 512Mi
            limits:
              memory: 2Gi
