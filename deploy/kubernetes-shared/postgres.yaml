# The shared job store: one PostgreSQL server (Debian's postgres image family; any PostgreSQL
# 13 or later works, the server creates its tables at start-up). A managed database or a
# CloudNativePG Cluster can replace this: point job_store at it and keep the password Secret.
# One instance: the replicas tolerate its restart (health NOT_SERVING, writes refused, recovered
# when it is back); for no single point of failure run a replicated PostgreSQL instead.
apiVersion: v1
kind: Service
metadata:
  name: articulate3d-postgres
  labels:
    app.kubernetes.io/name: articulate3d-postgres
spec:
  selector:
    app.kubernetes.io/name: articulate3d-postgres
  ports:
    - name: postgres
      port: 5432
      targetPort: postgres
      protocol: TCP
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: articulate3d-postgres
  labels:
    app.kubernetes.io/name: articulate3d-postgres
spec:
  serviceName: articulate3d-postgres
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: articulate3d-postgres
  template:
    metadata:
      labels:
        app.kubernetes.io/name: articulate3d-postgres
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        runAsGroup: 999
        fsGroup: 999
      containers:
        - name: postgres
          image: postgres:15-bookworm
          imagePullPolicy: IfNotPresent
          # Each replica keeps job_store_connections + 1 connections: 10 replicas x 5 + headroom.
          args: ["-c", "max_connections=100", "-c", "shared_buffers=512MB"]
          env:
            - name: POSTGRES_USER
              value: articulate3d
            - name: POSTGRES_DB
              value: articulate3d
            - name: POSTGRES_PASSWORD_FILE
              value: /etc/articulate3d/postgres/password
            - name: PGDATA
              value: /var/lib/postgresql/data/pgdata
          ports:
            - name: postgres
              containerPort: 5432
              protocol: TCP
          resources:
            requests:
              cpu: "1"
              memory: 2Gi
            limits:
              memory: 4Gi
          readinessProbe:
            exec:
              command: ["pg_isready", "-U", "articulate3d", "-d", "articulate3d"]
            periodSeconds: 5
          livenessProbe:
            exec:
              command: ["pg_isready", "-U", "articulate3d", "-d", "articulate3d"]
            periodSeconds: 20
            failureThreshold: 6
          volumeMounts:
            - name: data
              mountPath: /var/lib/postgresql/data
            - name: password
              mountPath: /etc/articulate3d/postgres
              readOnly: true
      volumes:
        - name: password
          secret:
            secretName: articulate3d-postgres
  # Results and uploaded assets live here: size it for result_ttl_s worth of results.
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 100Gi
