# The database password (read by the server from a file, and by PostgreSQL at its first start)
# and the bearer tokens. Replace the example values; create them with e.g.
#   kubectl create secret generic articulate3d-postgres --from-literal=password="$(openssl rand -hex 24)"
#   kubectl create secret generic articulate3d-auth --from-file=tokens
apiVersion: v1
kind: Secret
metadata:
  name: articulate3d-postgres
  labels:
    app.kubernetes.io/name: articulate3d-postgres
type: Opaque
stringData:
  password: replace-with-a-long-random-database-password
---
apiVersion: v1
kind: Secret
metadata:
  name: articulate3d-auth
  labels:
    app.kubernetes.io/name: articulate3d
type: Opaque
stringData:
  tokens: |
    replace-with-a-long-random-pipeline-token run
    replace-with-a-long-random-dashboard-token read
