apiVersion: v1
kind: Service
metadata:
  name: articulate3d
  labels:
    app.kubernetes.io/name: articulate3d
spec:
  selector:
    app.kubernetes.io/name: articulate3d
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
    - name: metrics
      port: 9090
      targetPort: metrics
      protocol: TCP
