apiVersion: apps/v1
kind: Deployment
metadata:
  name: cyolo
  labels: {app: cyolo}
spec:
  replicas: 2
  selector:
    matchLabels: {app: cyolo}
  template:
    metadata:
      labels: {app: cyolo}
    spec:
      terminationGracePeriodSeconds: 30
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      containers:
        - name: cyolo
          image: complex-yolo:latest
          args: ["serve"]
          ports:
            - {name: http, containerPort: 8080}
            - {name: grpc, containerPort: 50051}
          env:
            # One single-threaded inference worker per CPU of the limit below.
            - {name: CYOLO_WORKERS, value: "2"}
            - {name: CYOLO_INTRA_THREADS, value: "1"}
            - {name: CYOLO_QUEUE_SIZE, value: "32"}
            # The admin routes (model reload) on the pod's loopback only: reach them with
            # `kubectl port-forward pod/POD 8081`. Without it (and without API keys) they are off.
            - {name: CYOLO_ADMIN_ADDR, value: "127.0.0.1:8081"}
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {cpu: "2", memory: 2Gi}
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
          startupProbe:
            httpGet: {path: /readyz, port: http}
            failureThreshold: 30
            periodSeconds: 2
