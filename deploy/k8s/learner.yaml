# The learner: gRPC (Learner + Evaluation + health + reflection) on 50051, Prometheus on 9090,
# checkpoints on a volume so a restarted pod resumes. One replica: it owns the weights.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: mantm-checkpoints
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 2Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mantm-learner
  labels:
    app.kubernetes.io/name: mantm-learner
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: mantm-learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mantm-learner
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM lets the learner finish its update and write a checkpoint.
      terminationGracePeriodSeconds: 180
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: learner
          image: mantm
          imagePullPolicy: IfNotPresent
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          command: ["mantm"]
          args:
            - serve
            - --listen
            - 0.0.0.0:50051
            - --metrics-listen
            - 0.0.0.0:9090
            - --checkpoint-dir
            - /data/checkpoints
            - --run-dir
            - /data/run
            - --config
            - /etc/mantm/train.yaml
            # Four updates' worth of episodes: queued episodes stay within a few versions of
            # the acting policy, and the drain on SIGTERM fits the 180 s grace period.
            - --queue-capacity
            - "16"
          env:
            - name: MANTM_AUTH_TOKEN
              valueFrom:
                secretKeyRef:
                  name: mantm-auth
                  key: token
            # Evaluation clients get this one: Evaluation and reflection only.
            - name: MANTM_EVAL_TOKEN
              valueFrom:
                secretKeyRef:
                  name: mantm-auth
                  key: eval-token
                  optional: true
            # People who watch the dashboard get this one: the dashboard only.
            - name: MANTM_DASHBOARD_TOKEN
              valueFrom:
                secretKeyRef:
                  name: mantm-auth
                  key: dashboard-token
                  optional: true
            - name: MANTM_LOG_JSON
              value: "true"
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9090
          # Ready: the Learner service takes chunks (not while stopping). Alive: the whole
          # server, which goes NOT_SERVING when the training thread has died.
          readinessProbe:
            grpc:
              port: 50051
              service: mantm.v1.Learner
            initialDelaySeconds: 5
            periodSeconds: 10
          livenessProbe:
            grpc:
              port: 50051
            initialDelaySeconds: 30
            periodSeconds: 20
            failureThreshold: 6
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              memory: 4Gi
          volumeMounts:
            - name: checkpoints
              mountPath: /data
            - name: config
              mountPath: /etc/mantm
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
        - name: checkpoints
          persistentVolumeClaim:
            claimName: mantm-checkpoints
        - name: config
          configMap:
            name: mantm-config
---
apiVersion: v1
kind: Service
metadata:
  name: mantm-learner
  labels:
    app.kubernetes.io/name: mantm-learner
  annotations:
    prometheus.io/scrape: "true"
    prometheus.io/port: "9090"
spec:
  selector:
    app.kubernetes.io/name: mantm-learner
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
    - name: metrics
      port: 9090
      targetPort: metrics
