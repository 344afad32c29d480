# Who may reach the detector's pods: only the ports the Service names (HTTP 8080, gRPC
# 50051), and only from pods labelled `cyolo-client: "true"` in this namespace, from the
# monitoring namespace (Prometheus scraping /metrics) and from the ingress controller's
# namespace. Adjust the selectors to your site (a CNI that enforces NetworkPolicy is needed:
# Calico, Cilium, ...). The admin listener (CYOLO_ADMIN_ADDR, 127.0.0.1:8081 in
# deployment.yaml) is on the pod's loopback and reachable only with
# `kubectl port-forward pod/POD 8081` (or `kubectl exec`); no rule here opens it.
# Live sensors (UDP) are not part of this Deployment; a pod that takes them needs a rule
# for its UDP port from the sensor network's ipBlock.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: cyolo
  labels: {app: cyolo}
spec:
  podSelector:
    matchLabels: {app: cyolo}
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels: {cyolo-client: "true"}
        - namespaceSelector:
            matchLabels: {kubernetes.io/metadata.name: monitoring}
        - namespaceSelector:
            matchLabels: {kubernetes.io/metadata.name: ingress-nginx}
      ports:
        - {protocol: TCP, port: http}
        - {protocol: TCP, port: grpc}
