//! The Kubernetes manifests of a campaign (docs/deployment.md#kubernetes), validated on
//! the client side with the Kubernetes API's own types (the `k8s-openapi` crate, API
//! 1.33: the first release where `backoffLimitPerIndex` is generally available).
//!
//! Each document of `campaign kubernetes`'s manifests is read into its API type and
//! written back: a misspelt or misplaced field (which the API types skip), a wrong
//! type, a missing required field or a wrong `apiVersion`/`kind` fails; every object
//! name must be an RFC 1123 DNS label (checked here from the RFC's rule, as the API
//! server does). Then what the documents mean is checked, and pod K's own command
//! line runs here with Kubernetes' `JOB_COMPLETION_INDEX`, with the ConfigMap's files
//! as its `/spec` and a folder as its `/results`: it must run exactly task K's runs,
//! and the collect Job's command line must then name the tasks still missing and,
//! in a pod, the re-run manifest, whose Jobs are validated the same way.

use k8s_openapi::api::batch::v1::Job;
use k8s_openapi::api::core::v1::{ConfigMap, Container, PodSpec};
use serde_json::Value;
use sinsbench_tests::{bin_dir, root, temp_dir};
use std::path::Path;
use std::process::Command;

/// The shipped campaign (40 runs) and its template.
const SHIPPED: [&str; 2] = ["delay_sweep.toml", "roll_template.toml"];
const TASKS: usize = 8;
const POD: usize = 5;

/// The manifest's documents: the `---`-separated JSON objects after the comment lines.
fn documents(manifest: &str) -> Vec<Value> {
    let mut parts = manifest.split("\n---\n");
    let head = parts.next().unwrap();
    assert!(
        head.lines().all(|l| l.starts_with('#')),
        "the manifest starts with something else than comments:\n{head}"
    );
    parts
        .map(|d| serde_json::from_str(d).unwrap_or_else(|e| panic!("{e}:\n{d}")))
        .collect()
}

/// RFC 1123 label (RFC 1123 sec. 2.1 with Kubernetes' lowercase rule): 1 to 63 of
/// `a-z`, `0-9`, `-`, not starting or ending with `-`.
fn dns_label(s: &str) -> bool {
    (1..=63).contains(&s.len())
        && s.bytes()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == b'-')
        && !s.starts_with('-')
        && !s.ends_with('-')
}

/// `doc` read into the API type `T` and written back: it must come back unchanged,
/// and its name must be a DNS label.
fn validated<T: serde::de::DeserializeOwned + serde::Serialize>(doc: &Value) -> T {
    let name = doc["metadata"]["name"].as_str().unwrap_or_default();
    assert!(dns_label(name), "object name {name:?} is not a DNS label");
    let t: T = serde_json::from_value(doc.clone())
        .unwrap_or_else(|e| panic!("not a valid {}: {e}", std::any::type_name::<T>()));
    let back = serde_json::to_value(&t).unwrap();
    assert_eq!(
        &back,
        doc,
        "{} lost or changed fields on the way through the API type",
        std::any::type_name::<T>()
    );
    t
}

fn pod_spec(job: &Job) -> &PodSpec {
    job.spec
        .as_ref()
        .and_then(|s| s.template.spec.as_ref())
        .expect("a pod template")
}

/// The one container of the job's pods, checked for the image's rules: the tool by
/// its path in the image, uid 10001, nothing writable but the volumes.
fn container<'a>(job: &'a Job, image: &str) -> &'a Container {
    let pod = pod_spec(job);
    assert_eq!(pod.restart_policy.as_deref(), Some("Never"));
    assert_eq!(pod.containers.len(), 1);
    let c = &pod.containers[0];
    assert_eq!(c.image.as_deref(), Some(image));
    assert_eq!(
        c.command.as_deref(),
        Some(&["/usr/local/bin/sinsbench-experiments".to_string()][..])
    );
    let s = c.security_context.as_ref().expect("a security context");
    assert_eq!(s.run_as_user, Some(10001));
    assert_eq!(s.run_as_non_root, Some(true));
    assert_eq!(s.read_only_root_filesystem, Some(true));
    assert_eq!(s.allow_privilege_escalation, Some(false));
    assert_eq!(
        s.capabilities.as_ref().and_then(|c| c.drop.as_deref()),
        Some(&["ALL".to_string()][..])
    );
    // Every mount names a volume of the pod; /tmp is writable scratch on a read-only root.
    let volumes: Vec<&str> = pod
        .volumes
        .as_deref()
        .unwrap_or_default()
        .iter()
        .map(|v| v.name.as_str())
        .collect();
    let mounts: Vec<(&str, &str)> = c
        .volume_mounts
        .as_deref()
        .unwrap_or_default()
        .iter()
        .map(|m| {
            assert!(volumes.contains(&m.name.as_str()), "mount of {}", m.name);
            (m.name.as_str(), m.mount_path.as_str())
        })
        .collect();
    assert_eq!(
        mounts,
        [("spec", "/spec"), ("results", "/results"), ("tmp", "/tmp")]
    );
    c
}

/// `args` with the pod's mount points replaced by local folders.
fn local_args(args: &[String], spec: &Path, results: &Path) -> Vec<String> {
    args.iter()
        .map(|a| {
            if a == "/results" {
                results.display().to_string()
            } else if let Some(f) = a.strip_prefix("/spec/") {
                spec.join(f).display().to_string()
            } else {
                a.clone()
            }
        })
        .collect()
}

#[test]
fn kubernetes_manifests_pass_the_api_types_and_pod_k_runs_task_k() {
    let dir = temp_dir("campaign-k8s");
    for f in SHIPPED {
        std::fs::copy(root().join("campaigns").join(f), dir.join(f)).unwrap();
    }
    let image = "registry.example/sinsbench:test";
    let tool = || Command::new(bin_dir().join("sinsbench-experiments"));
    let manifests = |extra: &[&str]| {
        let out = dir.join("manifests");
        let o = tool()
            .args(["--prefix", "k8s-test", "campaign", "kubernetes"])
            .arg(dir.join(SHIPPED[0]))
            .args(["--tasks", &TASKS.to_string(), "--image", image])
            .args(["--parallelism", "3", "--claim", "bench-results"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        out
    };
    let out = manifests(&[]);
    let read = |name: &str| documents(&std::fs::read_to_string(out.join(name)).unwrap());
    let mut docs = read("campaign.yaml");
    assert_eq!(docs.len(), 2, "the ConfigMap and the campaign's Job");
    // Applied only once the campaign has completed: a file of its own.
    let collect_docs = read("collect.yaml");
    assert_eq!(collect_docs.len(), 1, "the collect Job");
    docs.extend(collect_docs);

    // The ConfigMap carries the spec and its template, byte for byte.
    let cm: ConfigMap = validated(&docs[0]);
    let data = cm.data.as_ref().expect("the ConfigMap's data");
    let spec_text = std::fs::read_to_string(dir.join(SHIPPED[0])).unwrap();
    let template_text = std::fs::read_to_string(dir.join(SHIPPED[1])).unwrap();
    assert_eq!(data.get("campaign.toml"), Some(&spec_text));
    assert_eq!(data.get(SHIPPED[1]), Some(&template_text));
    assert_eq!(data.len(), 2);
    let cm_name = cm.metadata.name.as_deref().expect("the ConfigMap's name");

    // The campaign's Job: indexed, one completion per task, each index retried once.
    let job: Job = validated(&docs[1]);
    let spec = job.spec.as_ref().unwrap();
    assert_eq!(spec.completion_mode.as_deref(), Some("Indexed"));
    assert_eq!(spec.completions, Some(TASKS as i32));
    assert_eq!(spec.parallelism, Some(3));
    assert_eq!(spec.backoff_limit_per_index, Some(1));
    let pod = pod_spec(&job);
    let vol = |name: &str| {
        pod.volumes
            .as_deref()
            .unwrap_or_default()
            .iter()
            .find(|v| v.name == name)
            .unwrap_or_else(|| panic!("no volume {name}"))
    };
    assert_eq!(vol("spec").config_map.as_ref().unwrap().name, cm_name);
    assert_eq!(
        vol("results")
            .persistent_volume_claim
            .as_ref()
            .unwrap()
            .claim_name,
        "bench-results"
    );
    assert!(vol("tmp").empty_dir.is_some());
    let task = container(&job, image);
    let task_args = task.args.clone().expect("the task's arguments");
    // The index comes from the pod's JOB_COMPLETION_INDEX, never a fixed --task.
    assert!(!task_args.iter().any(|a| a == "--task"), "{task_args:?}");
    let at = task_args.iter().position(|a| a == "campaign").unwrap();
    assert_eq!(
        task_args[at..],
        [
            "campaign",
            "task",
            "/spec/campaign.toml",
            "--out",
            "/results",
            "--tasks",
            "8"
        ]
    );

    // The collect Job: once, on the same volumes.
    let collect: Job = validated(&docs[2]);
    assert_eq!(collect.spec.as_ref().unwrap().backoff_limit, Some(0));
    assert_eq!(collect.spec.as_ref().unwrap().completion_mode, None);
    let collect_args = container(&collect, image)
        .args
        .clone()
        .expect("collect's arguments");
    assert_eq!(
        collect_args,
        [
            "campaign",
            "collect",
            "/spec/campaign.toml",
            "--out",
            "/results",
            "--tasks",
            "8"
        ]
    );

    // Pod POD's command line, here: the ConfigMap's files as /spec.
    let spec_dir = dir.join("spec");
    std::fs::create_dir_all(&spec_dir).unwrap();
    for (name, text) in data {
        std::fs::write(spec_dir.join(name), text).unwrap();
    }
    let results = dir.join("results");
    let o = tool()
        .args(local_args(&task_args, &spec_dir, &results))
        .env("JOB_COMPLETION_INDEX", POD.to_string())
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "pod {POD}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let record: Value = serde_json::from_str(
        &std::fs::read_to_string(results.join(format!("tasks/task-{POD:04}/task.json"))).unwrap(),
    )
    .unwrap();
    assert_eq!(record["task"], POD);
    assert_eq!(record["tasks"], TASKS);
    // Task K of N takes the runs i with i mod N = K: 5, 13, 21, 29, 37 of 40.
    let runs: Vec<u64> = record["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["index"].as_u64().unwrap())
        .collect();
    assert_eq!(runs, [5, 13, 21, 29, 37]);
    let tasks_dir: Vec<String> = std::fs::read_dir(results.join("tasks"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(tasks_dir, [format!("task-{POD:04}")]);

    // The collect Job's command line before the other pods ran: it names them.
    let o = tool()
        .args(local_args(&collect_args, &spec_dir, &results))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "collect succeeded with 7 tasks missing"
    );
    assert!(err.contains("7 of 8 tasks missing"), "{err}");
    for k in (0..TASKS).filter(|&k| k != POD) {
        assert!(
            err.contains(&format!("task {k}:")),
            "task {k} not named: {err}"
        );
    }
    assert!(
        err.contains("--task K"),
        "no way to re-run them named: {err}"
    );
    assert!(!results.join("sweep.csv").exists());
    // In a pod (Kubernetes sets KUBERNETES_SERVICE_HOST) it names the re-run manifest.
    let o = tool()
        .args(local_args(&collect_args, &spec_dir, &results))
        .env("KUBERNETES_SERVICE_HOST", "10.96.0.1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--rerun 0,1,2,3,4,6,7"), "{err}");

    // The re-run manifests: a plain Job per task, each with its --task, and a collect
    // Job of its own name (the first one has run already).
    let out = manifests(&["--rerun", "2,6"]);
    let rerun = documents(&std::fs::read_to_string(out.join("rerun.yaml")).unwrap());
    assert_eq!(rerun.len(), 3, "the ConfigMap and two Jobs");
    assert_eq!(validated::<ConfigMap>(&rerun[0]).data.as_ref(), Some(data));
    for (doc, k) in rerun[1..].iter().zip([2, 6]) {
        let job: Job = validated(doc);
        assert_eq!(job.spec.as_ref().unwrap().completion_mode, None);
        assert_eq!(job.spec.as_ref().unwrap().backoff_limit, Some(1));
        let args = container(&job, image).args.clone().unwrap();
        let at = args.iter().position(|a| a == "campaign").unwrap();
        assert_eq!(args[at..task_args.len()], task_args[at..]);
        assert_eq!(
            args[task_args.len()..],
            ["--task".to_string(), k.to_string()]
        );
    }
    let recollect = documents(&std::fs::read_to_string(out.join("recollect.yaml")).unwrap());
    let recollect: Job = validated(&recollect[0]);
    assert_ne!(recollect.metadata.name, collect.metadata.name);
    assert_eq!(
        container(&recollect, image).args.as_deref(),
        Some(&collect_args[..])
    );
}

#[test]
fn kubernetes_manifests_refuse_names_the_api_would_refuse() {
    let dir = temp_dir("campaign-k8s-names");
    let spec = std::fs::read_to_string(root().join("campaigns").join(SHIPPED[0])).unwrap();
    std::fs::copy(
        root().join("campaigns").join(SHIPPED[1]),
        dir.join(SHIPPED[1]),
    )
    .unwrap();
    // The campaign name is fine for Slurm and key prefixes, not for Kubernetes objects.
    std::fs::write(
        dir.join("c.toml"),
        spec.replace("name = \"delay-sweep\"", "name = \"Delay_Sweep\""),
    )
    .unwrap();
    let run = |extra: &[&str]| {
        let o = Command::new(bin_dir().join("sinsbench-experiments"))
            .args(["campaign", "kubernetes"])
            .arg(dir.join("c.toml"))
            .args(["--tasks", "4", "--image", "x", "--out"])
            .arg(dir.join("m"))
            .args(extra)
            .output()
            .unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let err = run(&[]);
    assert!(
        err.contains("name = \"Delay_Sweep\"") && err.contains("lowercase"),
        "{err}"
    );
    assert!(
        !dir.join("m").exists(),
        "manifests written for a refused name"
    );
    std::fs::write(dir.join("c.toml"), &spec).unwrap();
    let err = run(&["--claim", "Results"]);
    assert!(err.contains("--claim \"Results\""), "{err}");
    let err = run(&["--rerun", "4"]);
    assert!(err.contains("--rerun 4: must be below --tasks 4"), "{err}");
}
