# Who may reach the sensor pods: the sensors' UDP ports from the sensor network only
# (adjust the ipBlock to the site's), HTTP from the same clients as the detector's
# policy (networkpolicy.yaml) and from the other sensor pods (peer look-ups).
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: cyolo-sensors
  labels: {app: cyolo-sensors}
spec:
  podSelector:
    matchLabels: {app: cyolo-sensors}
  policyTypes: [Ingress]
  ingress:
    - from:
        - ipBlock: {cidr: 10.20.0.0/16}
      ports:
        - {protocol: UDP, port: lidar-0}
        - {protocol: UDP, port: lidar-1}
        - {protocol: UDP, port: lidar-2}
        - {protocol: UDP, port: lidar-3}
    - from:
        - podSelector:
            matchLabels: {cyolo-client: "true"}
        - podSelector:
            matchLabels: {app: cyolo-sensors}
        - namespaceSelector:
            matchLabels: {kubernetes.io/metadata.name: monitoring}
      ports:
        - {protocol: TCP, port: http}
