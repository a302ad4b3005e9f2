//! The claims ARCHITECTURE.md makes about the house of crates, checked against cargo's
//! own view of the dependency graph: the science crates hold no IO runtime (no tokio,
//! no zenoh in their normal dependency tree), and dependencies point one way (no
//! science crate depends on the plumbing or a service).

use std::process::Command;

/// The science crates, the cores and the recording layout (ARCHITECTURE.md, "Crates":
/// science, wire, cores).
const SCIENCE: [&str; 10] = [
    "sins-core",
    "sinsbench-motion",
    "sinsbench-imu",
    "sinsbench-nav",
    "sinsbench-scenario",
    "sinsbench-proto",
    "sinsbench-stream",
    "sinsbench-cores",
    "sinsbench-recording",
    "sinsbench-fuzz-targets",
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
    // sins-core <- motion <- imu-model <- navigation <- stream <- scenario <- cores;
    // proto beside them, below motion (the wire conversions live in the science crate
    // that owns a type).
    let order = [
        "sinsbench-proto",
        "sins-core",
        "sinsbench-motion",
        "sinsbench-imu",
        "sinsbench-nav",
        "sinsbench-stream",
        "sinsbench-scenario",
        "sinsbench-cores",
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

/// The non-test code of the workspace's crates (`src/`, outside `#[cfg(test)]`).
fn source_lines() -> Vec<(String, usize, String)> {
    let root = sinsbench_tests::root();
    let mut out = Vec::new();
    let mut stack: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().path().join("src"))
        .filter(|p| p.is_dir())
        .collect();
    stack.push(root.join("examples/rust-subscriber/src"));
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let text = std::fs::read_to_string(&p).unwrap();
                for (i, line) in text.lines().enumerate() {
                    if line.trim_start().starts_with("#[cfg(test)]") {
                        break;
                    }
                    out.push((p.display().to_string(), i + 1, line.to_string()));
                }
            }
        }
    }
    out
}

/// ARCHITECTURE.md: `SampleClock` is the only sample index ↔ time conversion (the
/// IMU, the navigator and the scorer then agree on every `t_k` to the last bit:
/// `k * (1 / rate)` is an ulp off `k / rate` for some `k`). This looks for the
/// hand-written forms, `k as f64 * h` and `k as f64 / rate`, in every non-test source;
/// a line that multiplies by a period that is no sample clock says so with the comment
/// `(a period, not a sample clock)`.
#[test]
fn no_code_converts_a_sample_index_to_time_but_the_clock() {
    let interval = [
        " * h",
        " * dt",
        " * h_s",
        " * self.h",
        " * step_s",
        " * interval",
    ];
    let mut found = Vec::new();
    for (file, n, line) in source_lines() {
        if file.ends_with("sins-core/src/clock.rs")
            || line.contains("(a period, not a sample clock)")
        {
            continue;
        }
        let code = line.split("//").next().unwrap_or("");
        let by_interval = interval.iter().any(|m| {
            code.match_indices(&format!(" as f64{m}")).any(|(i, s)| {
                !code[i + s.len()..].starts_with(|c: char| c.is_alphanumeric() || c == '_')
            })
        });
        let by_rate = code.contains(" as f64 / f64::from(") && code.contains("rate");
        if by_interval || by_rate {
            found.push(format!("{file}:{n}: {}", line.trim()));
        }
    }
    assert!(
        found.is_empty(),
        "index-to-time conversions outside sins_core::clock (use SampleClock::t_s / t_ns): {found:#?}"
    );
}

/// Every `.rs` file of a target: a binary's own file; a library's `src/` tree without
/// the package's binaries (`main.rs`, `bin/`).
fn target_files(kind: &str, src_path: &std::path::Path) -> Vec<std::path::PathBuf> {
    if kind != "lib" {
        return vec![src_path.to_path_buf()];
    }
    let dir = src_path.parent().unwrap();
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                if !(d == dir && p.ends_with("bin")) {
                    stack.push(p);
                }
            } else if p.extension().is_some_and(|x| x == "rs")
                && !(d == dir && p.ends_with("main.rs"))
            {
                out.push(p);
            }
        }
    }
    out
}

/// The workspace's targets built without a test harness (`test = false`: no unit-test
/// binary of their own, each of which would link zenoh) hold no test that would then
/// never run, and the libraries without doc-tests (`doctest = false`) hold no code
/// block rustdoc would have compiled (only fences tagged `text`, `toml`, `sh`, `json`).
#[test]
fn targets_without_a_test_harness_hold_no_tests() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(sinsbench_tests::root())
        .args([
            "metadata",
            "--no-deps",
            "--offline",
            "--format-version",
            "1",
        ])
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (mut without_harness, mut offences) = (0, Vec::new());
    for package in meta["packages"].as_array().unwrap() {
        for target in package["targets"].as_array().unwrap() {
            let kind = target["kind"][0].as_str().unwrap();
            if !matches!(kind, "lib" | "bin") {
                continue;
            }
            let src = std::path::PathBuf::from(target["src_path"].as_str().unwrap());
            let name = format!("{} {kind} {}", package["name"], target["name"]);
            let no_test = target["test"] == false;
            let no_doctest = kind == "lib" && target["doctest"] == false;
            without_harness += usize::from(no_test);
            for file in target_files(kind, &src) {
                let text = std::fs::read_to_string(&file).unwrap();
                if no_test
                    && (text.contains("#[test]")
                        || text.contains("proptest!")
                        || text.contains("#[cfg(test)]"))
                {
                    offences.push(format!(
                        "{name}: test = false, yet {} has tests",
                        file.display()
                    ));
                }
                if no_doctest {
                    let mut open = false;
                    for line in text.lines() {
                        let l = line.trim_start();
                        let Some(fence) = l
                            .strip_prefix("//! ```")
                            .or_else(|| l.strip_prefix("/// ```"))
                        else {
                            continue;
                        };
                        if !open && !matches!(fence.trim(), "text" | "toml" | "sh" | "json") {
                            offences.push(format!(
                                "{name}: doctest = false, yet {} has a ```{fence} block",
                                file.display()
                            ));
                        }
                        open = !open;
                    }
                }
            }
        }
    }
    // The check sees the targets it is meant to: every service binary is one.
    assert!(
        without_harness >= 19,
        "only {without_harness} targets without a harness"
    );
    assert!(offences.is_empty(), "{offences:#?}");
}
