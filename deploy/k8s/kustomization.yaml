apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
# deployment.yaml + hpa.yaml: the stateless /v1/detect and gRPC Detect service, scaled on
# request load. statefulset.yaml + service-sensors.yaml + pdb.yaml: the live sensors,
# scaled by sensor (--shard auto), never by an autoscaler.
resources: [deployment.yaml, service.yaml, hpa.yaml, servicemonitor.yaml, prometheusrule.yaml, networkpolicy.yaml, statefulset.yaml, service-sensors.yaml, pdb.yaml, sensors-configmap.yaml, networkpolicy-sensors.yaml, servicemonitor-sensors.yaml]
