//! Every reference to the physics document points to a section that exists, and the
//! repository stands alone: nothing cites a file outside it or an internal issue number.
//!
//! A citation is `docs/physics.md#<anchor>` (or `physics.md#<anchor>`) anywhere in the
//! code, tests, scenarios and documents, or `(#<anchor>)` inside docs/physics.md itself;
//! a section is an `<a id="<anchor>"></a>` line in docs/physics.md.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The repository's text files (sources, scenarios, documents, scripts), without build
/// output and fixtures.
fn text_files() -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            if p.is_dir() {
                if !matches!(name.as_str(), "target" | ".git" | "fixtures" | "figures")
                    && !name.starts_with('.')
                {
                    stack.push(p);
                }
            } else if ["rs", "md", "toml", "yaml", "py", "sh", "proto", "txt"]
                .iter()
                .any(|x| name.ends_with(&format!(".{x}")))
                || name == "run"
            {
                out.push(p);
            }
        }
    }
    out
}

fn anchors_cited(text: &str, marker: &str) -> Vec<String> {
    let mut v = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find(marker) {
        let after = &rest[i + marker.len()..];
        let a: String = after
            .chars()
            .take_while(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '-')
            .collect();
        v.push(a.trim_end_matches('-').to_string());
        rest = after;
    }
    v
}

#[test]
fn every_cited_section_of_the_physics_document_exists() {
    let doc = std::fs::read_to_string(root().join("docs/physics.md")).unwrap();
    let sections: BTreeSet<String> = anchors_cited(&doc, "<a id=\"").into_iter().collect();
    assert!(sections.len() >= 15, "sections: {sections:?}");
    let mut cited = 0;
    let mut missing = Vec::new();
    for f in text_files() {
        let text = std::fs::read_to_string(&f).unwrap_or_default();
        let mut anchors = anchors_cited(&text, "physics.md#");
        if f.ends_with("docs/physics.md") {
            anchors.extend(anchors_cited(&text, "(#"));
        }
        // `#<anchor>` in the descriptions of the scheme itself is not a citation.
        for a in anchors.into_iter().filter(|a| !a.is_empty()) {
            cited += 1;
            if !sections.contains(&a) {
                missing.push(format!("{}: #{a}", f.display()));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "cited sections that do not exist: {missing:#?}"
    );
    // The code, tests and documents do cite it (a scan that finds nothing proves nothing).
    assert!(cited >= 50, "only {cited} citations found");
}

#[test]
fn nothing_cites_a_file_outside_the_repository_or_an_issue_number() {
    let mut bad = Vec::new();
    // Built from pieces so that this file does not match itself.
    let physics = ["PHYSICS", ".md"].concat();
    let shared = ["../", "shared/"].concat();
    for f in text_files() {
        let text = std::fs::read_to_string(&f).unwrap_or_default();
        for (n, line) in text.lines().enumerate() {
            let lower = line.to_lowercase();
            let issue = lower
                .match_indices("issue #")
                .any(|(i, m)| lower[i + m.len()..].starts_with(|c: char| c.is_ascii_digit()));
            if line.contains(&physics) || line.contains(&shared) || issue {
                bad.push(format!("{}:{}: {}", f.display(), n + 1, line.trim()));
            }
        }
    }
    assert!(bad.is_empty(), "{bad:#?}");
}
