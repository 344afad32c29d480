//! The shipped Prometheus alert rules (`deploy/prometheus/alerts.yml`): each rule is
//! complete, and every `cyolo_*` series an expression reads is one the server exports
//! (so a renamed metric cannot leave an alert that never fires). With `promtool` on the
//! PATH the file is also checked by Prometheus itself and its unit tests
//! (`alerts_test.yml`) run; under CI without it those tests fail.

#[path = "common/input.rs"]
mod input;

use complex_yolo::metrics::Metrics;
use complex_yolo::sensor::{SensorCollector, SensorHub};
use complex_yolo::zone::{ZoneConfig, ZoneContext};
use std::collections::BTreeSet;
use std::path::Path;

const RULES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/prometheus/alerts.yml");

#[derive(serde::Deserialize)]
struct RuleFile {
    groups: Vec<Group>,
}

#[derive(serde::Deserialize)]
struct Group {
    name: String,
    rules: Vec<Rule>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Rule {
    alert: String,
    expr: String,
    #[serde(rename = "for")]
    for_: String,
    labels: std::collections::BTreeMap<String, String>,
    annotations: std::collections::BTreeMap<String, String>,
}

/// Every series name the server exports, histograms with their `_bucket` / `_sum` /
/// `_count` names, sensor series included.
fn exported() -> BTreeSet<String> {
    let m = Metrics::new().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let zones = dir.path().join("zones.yaml");
    std::fs::write(
        &zones,
        "zones:\n  - name: z\n    polygon: [[0, 0], [1, 0], [1, 1]]\n    classes: [Car]\n",
    )
    .unwrap();
    let hub = SensorHub::new(
        vec!["s=udp://127.0.0.1:1,type=vlp-16".parse().unwrap()],
        &Default::default(),
        std::sync::Arc::new(
            ZoneConfig::load(
                &zones,
                std::sync::Arc::new(|| ZoneContext {
                    classes: vec!["Car".into()],
                    sensors: Vec::new(),
                }),
            )
            .unwrap(),
        ),
    );
    m.registry()
        .register(Box::new(SensorCollector::new(hub).unwrap()))
        .unwrap();
    complex_yolo::service::register_instance(m.registry(), Default::default()).unwrap();
    m.set_model_info("m", "1", "cpu", true);
    m.declare_classes(["Car", "Pedestrian", "Cyclist"]);
    m.render()
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .map(|l| l.split(['{', ' ']).next().unwrap().to_string())
        .collect()
}

fn metric_names(expr: &str) -> Vec<String> {
    let mut names = Vec::new();
    let bytes = expr.as_bytes();
    let mut i = 0;
    while let Some(at) = expr[i..].find("cyolo_") {
        let start = i + at;
        let mut end = start;
        while end < bytes.len() && (bytes[end].is_ascii_alphanumeric() || bytes[end] == b'_') {
            end += 1;
        }
        names.push(expr[start..end].to_string());
        i = end;
    }
    names
}

#[test]
fn alert_rules_are_complete_and_read_exported_series() {
    let text = std::fs::read_to_string(RULES).unwrap();
    let file: RuleFile = serde_norway::from_str(&text).unwrap();
    let exported = exported();
    let mut alerts = BTreeSet::new();
    for g in &file.groups {
        assert!(!g.name.is_empty());
        for r in &g.rules {
            assert!(
                alerts.insert(r.alert.clone()),
                "duplicate alert {}",
                r.alert
            );
            assert!(
                matches!(
                    r.labels.get("severity").map(String::as_str),
                    Some("critical" | "warning")
                ),
                "{}: severity",
                r.alert
            );
            assert!(
                r.annotations.contains_key("summary"),
                "{}: summary",
                r.alert
            );
            assert!(
                r.for_.ends_with('m') || r.for_.ends_with('s'),
                "{}: for {}",
                r.alert,
                r.for_
            );
            for name in metric_names(&r.expr) {
                assert!(
                    exported.contains(&name),
                    "{}: {name} is not a series the server exports",
                    r.alert
                );
            }
        }
    }
    for want in [
        "CyoloServerErrors",
        "CyoloQueueSaturated",
        "CyoloLatencyOverBudget",
        "CyoloSensorSilent",
    ] {
        assert!(alerts.contains(want), "missing {want}");
    }
    // Prometheus loads the file.
    let prom = std::fs::read_to_string(Path::new(RULES).with_file_name("prometheus.yml")).unwrap();
    assert!(prom.contains("alerts.yml"));
}

/// Runs `promtool ARGS` and asserts it succeeded; `false` when promtool is not installed
/// (which fails under CI, see [`input::missing`]).
fn promtool(args: &[&std::ffi::OsStr]) -> bool {
    let Ok(out) = std::process::Command::new("promtool").args(args).output() else {
        input::missing(
            "promtool",
            "install Prometheus's promtool (Debian: `apt-get install prometheus`), as .ci/run does",
        );
        return false;
    };
    assert!(
        out.status.success(),
        "promtool {args:?}:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    true
}

#[test]
fn promtool_accepts_the_rules_when_installed() {
    promtool(&["check".as_ref(), "rules".as_ref(), RULES.as_ref()]);
}

/// The rules' unit tests (`deploy/prometheus/alerts_test.yml`: a sensor going silent
/// fires `CyoloSensorSilent` after a minute, for that sensor only, and it resolves when
/// the sensor sends again) pass in `promtool test rules`.
#[test]
fn promtool_rule_unit_tests_pass_when_installed() {
    let tests = Path::new(RULES).with_file_name("alerts_test.yml");
    if !promtool(&["test".as_ref(), "rules".as_ref(), tests.as_os_str()]) {
        return;
    }
    let text = std::fs::read_to_string(&tests).unwrap();
    assert!(text.contains("alertname: CyoloSensorSilent"));
}

#[test]
fn the_name_scanner_finds_every_series() {
    assert_eq!(
        metric_names("rate(cyolo_a_total[5m]) / cyolo_b{x=\"y\"}"),
        ["cyolo_a_total", "cyolo_b"]
    );
}

#[test]
fn dashboard_panels_read_exported_series() {
    let path = Path::new(RULES)
        .parent()
        .and_then(Path::parent)
        .unwrap()
        .join("grafana/dashboards/cyolo.json");
    let dashboard: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let exported = exported();
    let panels = dashboard["panels"].as_array().unwrap();
    assert!(panels.len() >= 10);
    for p in panels {
        let targets = p["targets"].as_array().unwrap();
        assert!(!targets.is_empty(), "{}: no query", p["title"]);
        for t in targets {
            let expr = t["expr"].as_str().unwrap();
            let names = metric_names(expr);
            assert!(!names.is_empty(), "{}: {expr}", p["title"]);
            for name in names {
                assert!(
                    exported.contains(&name),
                    "panel {}: {name} is not a series the server exports",
                    p["title"]
                );
            }
        }
    }
}

/// The Prometheus Operator's copy of the rules (`deploy/k8s/prometheusrule.yaml`) holds
/// exactly the groups of `alerts.yml`, and kustomize applies it.
#[test]
fn the_kubernetes_prometheus_rule_matches_the_alert_file() {
    let read = |p: &str| -> serde_norway::Value {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(p);
        serde_norway::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
    };
    let rules = read("deploy/prometheus/alerts.yml");
    let crd = read("deploy/k8s/prometheusrule.yaml");
    assert_eq!(crd["kind"], serde_norway::Value::from("PrometheusRule"));
    assert!(rules["groups"].as_sequence().is_some_and(|g| !g.is_empty()));
    assert_eq!(
        crd["spec"]["groups"], rules["groups"],
        "deploy/k8s/prometheusrule.yaml differs from deploy/prometheus/alerts.yml"
    );
    let kustomization = read("deploy/k8s/kustomization.yaml");
    let resources = kustomization["resources"].as_sequence().unwrap();
    assert!(resources.contains(&serde_norway::Value::from("prometheusrule.yaml")));
}

/// The Kubernetes files lock the service down as the README says: the NetworkPolicy is
/// applied and opens only the ports the Service names, and the admin routes listen on the
/// pod's loopback (`CYOLO_ADMIN_ADDR`), on no port the Service or the policy opens.
#[test]
fn the_kubernetes_files_keep_the_admin_routes_on_loopback() {
    let read = |p: &str| -> serde_norway::Value {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(p);
        serde_norway::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
    };
    let kustomization = read("deploy/k8s/kustomization.yaml");
    let resources = kustomization["resources"].as_sequence().unwrap();
    assert!(resources.contains(&serde_norway::Value::from("networkpolicy.yaml")));
    let policy = read("deploy/k8s/networkpolicy.yaml");
    assert_eq!(policy["kind"], serde_norway::Value::from("NetworkPolicy"));
    let service = read("deploy/k8s/service.yaml");
    let names = |ports: &serde_norway::Value, key: &str| -> Vec<String> {
        let ports = ports.as_sequence().unwrap();
        let names = ports.iter().map(|p| p[key].as_str().unwrap().to_string());
        names.collect()
    };
    let served = names(&service["spec"]["ports"], "name");
    for rule in policy["spec"]["ingress"].as_sequence().unwrap() {
        for port in names(&rule["ports"], "port") {
            assert!(
                served.contains(&port),
                "the policy opens {port}, not a Service port"
            );
        }
    }
    let deployment = read("deploy/k8s/deployment.yaml");
    let container = &deployment["spec"]["template"]["spec"]["containers"][0];
    let env = container["env"].as_sequence().unwrap();
    let admin = env
        .iter()
        .find(|e| e["name"].as_str() == Some("CYOLO_ADMIN_ADDR"))
        .and_then(|e| e["value"].as_str())
        .expect("deployment.yaml sets CYOLO_ADMIN_ADDR");
    let admin: std::net::SocketAddr = admin.parse().unwrap();
    assert!(admin.ip().is_loopback(), "{admin}");
    for port in container["ports"].as_sequence().unwrap() {
        assert_ne!(
            port["containerPort"].as_u64(),
            Some(u64::from(admin.port()))
        );
    }
}

fn read_yaml(p: &str) -> serde_norway::Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(p);
    let mut v: serde_norway::Value =
        serde_norway::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    v.apply_merge().unwrap();
    v
}

/// The `value` of env var `name` of a container, if set.
fn env_of<'a>(container: &'a serde_norway::Value, name: &str) -> Option<&'a str> {
    let env = container["env"].as_sequence()?;
    env.iter()
        .find(|e| e["name"].as_str() == Some(name))
        .and_then(|e| e["value"].as_str())
}

/// Runs an offline validator (`tool ARGS`) and asserts it passed; `false` when it is not
/// installed (which fails under CI, see [`input::missing`]).
fn validator(tool: &str, args: &[&str]) -> bool {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let Ok(out) = std::process::Command::new(tool)
        .args(args)
        .current_dir(dir)
        .output()
    else {
        input::missing(
            tool,
            "pip install kubernetes-validate check-jsonschema (offline schemas), as .ci/run does",
        );
        return false;
    };
    assert!(
        out.status.success(),
        "{tool} {args:?}:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    true
}

/// Every built-in Kubernetes manifest of the kustomization passes `kubernetes-validate
/// --strict` (the API's own schemas, no unknown field); the Prometheus operator's custom
/// resources are not in its schemas and are left out.
#[test]
fn kubernetes_validate_strict_accepts_the_manifests_when_installed() {
    let kustomization = read_yaml("deploy/k8s/kustomization.yaml");
    let files: Vec<String> = kustomization["resources"]
        .as_sequence()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap().to_string())
        .filter(|f| !f.starts_with("servicemonitor") && f != "prometheusrule.yaml")
        .map(|f| format!("deploy/k8s/{f}"))
        .collect();
    assert!(
        files.iter().any(|f| f.ends_with("statefulset.yaml")),
        "{files:?}"
    );
    let mut args = vec!["--strict"];
    args.extend(files.iter().map(String::as_str));
    validator("kubernetes-validate", &args);
}

/// The compose file is valid against the Compose Specification's schema.
#[test]
fn the_compose_file_passes_the_compose_spec_when_installed() {
    validator(
        "check-jsonschema",
        &[
            "--builtin-schema",
            "vendor.compose-spec",
            "deploy/docker-compose.yml",
        ],
    );
}

/// Sensor traffic scales by sensor: a StatefulSet whose pods take their shard from their
/// ordinal (count = replicas) over one sensors file, a headless Service with the UDP
/// ports the pods open, a PodDisruptionBudget over the same pods, and no autoscaler on it
/// (the HPA scales the stateless Deployment only).
#[test]
fn the_sensor_statefulset_shards_by_ordinal_behind_a_headless_service() {
    let set = read_yaml("deploy/k8s/statefulset.yaml");
    assert_eq!(set["kind"].as_str(), Some("StatefulSet"));
    let labels = &set["spec"]["template"]["metadata"]["labels"];
    assert_eq!(&set["spec"]["selector"]["matchLabels"], labels);
    let container = &set["spec"]["template"]["spec"]["containers"][0];
    assert_eq!(env_of(container, "CYOLO_SHARD"), Some("auto"));
    let replicas = set["spec"]["replicas"].as_u64().unwrap();
    let count: u64 = env_of(container, "CYOLO_SHARD_COUNT")
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(count, replicas, "CYOLO_SHARD_COUNT must equal replicas");
    let peer = env_of(container, "CYOLO_SHARD_PEER_URL").unwrap();
    let headless = read_yaml("deploy/k8s/service-sensors.yaml");
    let service = headless["metadata"]["name"].as_str().unwrap();
    assert_eq!(set["spec"]["serviceName"].as_str(), Some(service));
    assert_eq!(headless["spec"]["clusterIP"].as_str(), Some("None"));
    assert_eq!(&headless["spec"]["selector"], labels);
    let pod = format!(
        "{}-{{index}}.{service}",
        set["metadata"]["name"].as_str().unwrap()
    );
    assert!(
        peer.contains(&pod),
        "{peer} names the pods' stable DNS names ({pod})"
    );
    // `--shard auto` reads the ordinal of every pod name the StatefulSet gives.
    for i in 0..replicas as u32 {
        let host = format!("{}-{i}", set["metadata"]["name"].as_str().unwrap());
        let shard = complex_yolo::sensor::shard::Shard::from_hostname(&host, Some(count as u32));
        assert_eq!(shard.unwrap().index, i);
    }
    let udp = |ports: &serde_norway::Value, key: &str| -> BTreeSet<u64> {
        let ports = ports.as_sequence().unwrap();
        let udp = ports
            .iter()
            .filter(|p| p["protocol"].as_str() == Some("UDP"));
        udp.map(|p| p[key].as_u64().unwrap()).collect()
    };
    let opened = udp(&container["ports"], "containerPort");
    assert_eq!(udp(&headless["spec"]["ports"], "port"), opened);
    // The site's sensors file (the ConfigMap the pods mount) is one `serve` reads, and
    // every sensor's UDP port is one the pods open.
    let config = read_yaml("deploy/k8s/sensors-configmap.yaml");
    let text = config["data"]["sensors.yaml"].as_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("sensors.yaml");
    std::fs::write(&file, text).unwrap();
    let sensors = complex_yolo::sensor::spec::read_config(&file).unwrap();
    assert!(sensors.len() >= 2);
    for s in &sensors {
        assert!(opened.contains(&u64::from(s.url.port())), "{}", s.name);
    }
    let pdb = read_yaml("deploy/k8s/pdb.yaml");
    assert_eq!(pdb["kind"].as_str(), Some("PodDisruptionBudget"));
    assert_eq!(&pdb["spec"]["selector"]["matchLabels"], labels);
    let hpa = read_yaml("deploy/k8s/hpa.yaml");
    assert_eq!(
        hpa["spec"]["scaleTargetRef"]["kind"].as_str(),
        Some("Deployment")
    );
    let kustomization = read_yaml("deploy/k8s/kustomization.yaml");
    let resources = kustomization["resources"].as_sequence().unwrap();
    for f in [
        "statefulset.yaml",
        "service-sensors.yaml",
        "pdb.yaml",
        "sensors-configmap.yaml",
    ] {
        assert!(resources.contains(&serde_norway::Value::from(f)), "{f}");
    }
}

/// Compose runs two instances sharded 0/2 and 1/2 over one sensors file, which between
/// them serve every sensor once, with Mosquitto, Prometheus scraping both and Grafana.
#[test]
fn compose_runs_two_shards_over_one_sensors_file() {
    use complex_yolo::sensor::shard::{ShardArg, ShardConfig};
    let compose = read_yaml("deploy/docker-compose.yml");
    let services = &compose["services"];
    for s in ["mosquitto", "prometheus", "grafana"] {
        assert!(services[s].is_mapping(), "{s}");
    }
    let sensors = complex_yolo::sensor::spec::read_config(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/site-sensors.yaml"),
    )
    .unwrap();
    let prom = std::fs::read_to_string(Path::new(RULES).with_file_name("prometheus.yml")).unwrap();
    let mut served = Vec::new();
    for name in ["cyolo-0", "cyolo-1"] {
        let s = &services[name];
        let env = &s["environment"];
        assert_eq!(
            env["CYOLO_SENSOR_CONFIG"].as_str(),
            Some("/etc/cyolo/sensors.yaml")
        );
        let mount = s["volumes"][0].as_str().unwrap();
        assert!(mount.starts_with("./site-sensors.yaml:"), "{name}: {mount}");
        assert!(
            env["CYOLO_MQTT_URL"]
                .as_str()
                .unwrap()
                .contains("mosquitto")
        );
        let ShardArg::Fixed(shard) = env["CYOLO_SHARD"].as_str().unwrap().parse().unwrap() else {
            panic!("{name}: a fixed shard");
        };
        assert_eq!(shard.count, 2);
        let (here, _) = ShardConfig::split(sensors.clone(), shard, None).unwrap();
        served.extend(here.into_iter().map(|s| s.name));
        assert!(
            prom.contains(&format!("{name}:8080")),
            "Prometheus scrapes {name}"
        );
    }
    served.sort();
    let mut all: Vec<String> = sensors.iter().map(|s| s.name.clone()).collect();
    all.sort();
    assert_eq!(served, all, "each sensor served by exactly one instance");
    let grafana = services["grafana"]["volumes"].as_sequence().unwrap();
    assert!(
        grafana
            .iter()
            .any(|v| v.as_str().unwrap().contains("grafana/provisioning"))
    );
}
