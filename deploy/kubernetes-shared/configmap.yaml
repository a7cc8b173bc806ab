# Server settings of the replicas that share one PostgreSQL job store (see docs/deploy.md,
# "Replicas sharing one PostgreSQL store"). The password is not here: it is a file from the
# articulate3d-postgres Secret (job_store_password_file).
apiVersion: v1
kind: ConfigMap
metadata:
  name: articulate3d-config
  labels:
    app.kubernetes.io/name: articulate3d
data:
  config.json: |
    {
      "listen": "0.0.0.0:50051",
      "metrics_listen": "0.0.0.0:9090",
      "data_dir": "/var/lib/articulate3d",
      "job_store": "postgresql://articulate3d-postgres:5432/articulate3d?user=articulate3d",
      "job_store_password_file": "/etc/articulate3d/postgres/password",
      "job_store_connections": 4,
      "lease_s": 10,
      "interrupted_policy": "requeue",
      "model_dir": "/models/mvdream-sd21",
      "model_precision": "auto",
      "heavy_slots": 1,
      "light_workers": 2,
      "intra_op_threads": 0,
      "max_queue": 64,
      "drain_grace_s": 120,
      "max_message_bytes": 67108864,
      "max_asset_bytes": 50331648,
      "result_ttl_s": 604800,
      "max_jobs_kept": 10000,
      "auth_tokens_file": "/etc/articulate3d/auth/tokens",
      "log_format": "json"
    }
