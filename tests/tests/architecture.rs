//! The claims ARCHITECTURE.md makes about the house of crates, checked against cargo's
//! own view of the dependency graph: the science crates hold no IO runtime (no tokio,
//! no zenoh in their normal dependency tree), and dependencies point one way (no
//! science crate depends on the plumbing or a service).

use std::process::Command;

/// The science crates and the cores (ARCHITECTURE.md, "Crates": science, wire, cores).
const SCIENCE: [&str; 7] = [
    "sins-core",
    "sinsbench-motion",
    "sinsbench-imu",
    "sinsbench-nav",
    "sinsbench-scenario",
    "sinsbench-proto",
    "sinsbench-cores",
];

/// Crates that only the plumbing, the services and the tools may depend on.
const NOT_IN_SCIENCE: [&str; 12] = [
    "tokio",
    "tokio-util",
    "zenoh",
    "sinsbench-bus",
    "table-sim",
    "imu-emu",
    "nav-client",
    "nav-eval",
    "sinsbench-record",
    "sinsbench",
    "sinsbench-experiments",
    "workspace-hack",
];

/// The package names in `cargo tree -p <package> -e normal`: what building the crate
/// alone compiles and links (build scripts' and proc macros' own trees excluded).
fn normal_tree(package: &str) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(sinsbench_tests::root())
        .args([
            "tree",
            "--locked",
            "--offline",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .args(["--format", "{p}", "-p", package])
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree -p {package} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("cargo tree prints UTF-8")
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

#[test]
fn no_science_crate_has_tokio_zenoh_or_a_service_in_its_tree() {
    let mut offences = Vec::new();
    for package in SCIENCE {
        let tree = normal_tree(package);
        assert!(
            tree.first().is_some_and(|p| p == package),
            "cargo tree -p {package} starts with the package itself: {tree:?}"
        );
        for dep in &tree {
            if NOT_IN_SCIENCE.contains(&dep.as_str())
                || dep.starts_with("zenoh")
                || dep.starts_with("tokio")
            {
                offences.push(format!("{package} -> {dep}"));
            }
        }
    }
    offences.sort();
    offences.dedup();
    assert!(
        offences.is_empty(),
        "science crates with IO in their normal tree (see `cargo tree -p <crate> -e normal -i <dep>`): {offences:?}"
    );
}

#[test]
fn the_science_crates_depend_on_each_other_one_way() {
    // sins-core <- motion <- imu-model <- navigation <- scenario; proto beside them,
    // below motion (the wire conversions live in the science crate that owns a type).
    let order = [
        "sinsbench-proto",
        "sins-core",
        "sinsbench-motion",
        "sinsbench-imu",
        "sinsbench-nav",
        "sinsbench-scenario",
    ];
    for (i, package) in order.iter().enumerate() {
        let tree = normal_tree(package);
        for later in &order[i + 1..] {
            assert!(
                !tree.iter().any(|d| d == later),
                "{package} depends on {later}: the science crates' order is {order:?}"
            );
        }
    }
}

/// The check sees what it is meant to: a crate that does hold zenoh shows it.
#[test]
fn the_tree_of_the_bus_holds_zenoh_and_tokio() {
    let tree = normal_tree("sinsbench-bus");
    assert!(tree.iter().any(|d| d == "zenoh"), "{tree:?}");
    assert!(tree.iter().any(|d| d == "tokio"), "{tree:?}");
}
