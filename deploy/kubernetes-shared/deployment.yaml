# Stateless replicas sharing one PostgreSQL job store (postgres.yaml): any pod accepts, runs and
# answers for any job, so pods can come and go (HPA, node loss) without losing work. One pod =
# one server process with its resident model; scale by replicas (hpa.yaml), not threads.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: articulate3d
  labels:
    app.kubernetes.io/name: articulate3d
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: articulate3d
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: articulate3d
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # Longer than drain_grace_s: SIGTERM drains (health NOT_SERVING, running jobs finish).
      terminationGracePeriodSeconds: 150
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: server
          image: articulate3d:latest
          imagePullPolicy: IfNotPresent
          args: ["--config", "/etc/articulate3d/config.json"]
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9090
              protocol: TCP
          resources:
            requests:
              cpu: "4"
              memory: 12Gi
            limits:
              memory: 16Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          # Native gRPC probes (grpc.health.v1). Loading the model can take minutes.
          startupProbe:
            grpc:
              port: 50051
              service: ""
            periodSeconds: 5
            failureThreshold: 120
          readinessProbe:
            grpc:
              port: 50051
              service: articulate3d.v1.Articulate3D
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50051
              service: ""
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 6
          volumeMounts:
            - name: config
              mountPath: /etc/articulate3d/config.json
              subPath: config.json
              readOnly: true
            - name: auth
              mountPath: /etc/articulate3d/auth
              readOnly: true
            - name: postgres
              mountPath: /etc/articulate3d/postgres
              readOnly: true
            - name: models
              mountPath: /models
              readOnly: true
            - name: jobs
              mountPath: /var/lib/articulate3d
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: articulate3d-config
        - name: auth
          secret:
            secretName: articulate3d-auth
        - name: postgres
          secret:
            secretName: articulate3d-postgres
        - name: models
          persistentVolumeClaim:
            claimName: articulate3d-models
            readOnly: true
        # Jobs, results and assets are in PostgreSQL; data_dir only keeps local copies of the
        # assets this pod read, so an emptyDir is enough.
        - name: jobs
          emptyDir:
            sizeLimit: 5Gi
        - name: tmp
          emptyDir: {}
