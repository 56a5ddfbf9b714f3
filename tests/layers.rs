//! The layer rule of ARCHITECTURE.md: each top-level module of `src/` uses
//! only the modules before it in `LAYERS` (and itself). An arrow against the
//! order, or a new module not placed in it, fails here with the file and
//! line. `main.rs`, `cli/` (the binary's own modules) and `lib.rs` sit
//! above everything.

use std::path::{Path, PathBuf};

/// Bottom first; ARCHITECTURE.md lists the same order.
const LAYERS: &[&str] = &[
    "error",
    "args",
    "fsutil",
    "progress",
    "tensor_file",
    "gpu",
    "ops",
    "robot",
    "scene",
    "data",
    "render",
    "model",
    "perception",
    "observe",
    "policy",
    "rollout",
    "eval",
    "plan",
    "train",
    "demo",
    "testing",
    "bench",
    "selftest",
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The `crate::NAME` references of one line of code (comments dropped).
fn crate_refs(line: &str) -> Vec<&str> {
    let code = line.split("//").next().unwrap_or("");
    code.match_indices("crate::")
        .filter(|(i, _)| {
            // Not `avoid_everything_crate::` or similar: a word boundary before.
            !code[..*i].ends_with(|c: char| c.is_alphanumeric() || c == '_')
        })
        .map(|(i, m)| {
            let rest = &code[i + m.len()..];
            let end = rest
                .find(|c: char| !(c.is_alphanumeric() || c == '_'))
                .unwrap_or(rest.len());
            &rest[..end]
        })
        .filter(|name| !name.is_empty())
        .collect()
}

#[test]
fn every_module_uses_only_the_layers_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    let rank = |m: &str| LAYERS.iter().position(|l| *l == m);
    let mut problems = Vec::new();
    for file in &files {
        let rel = file.strip_prefix(&src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        let module = first.trim_end_matches(".rs").to_string();
        if module == "main" || module == "lib" || module == "cli" {
            continue;
        }
        let Some(own) = rank(&module) else {
            problems.push(format!(
                "src/{}: module `{module}` is not in LAYERS",
                rel.display()
            ));
            continue;
        };
        let text = std::fs::read_to_string(file).unwrap();
        for (n, line) in text.lines().enumerate() {
            for used in crate_refs(line) {
                match rank(used) {
                    Some(r) if r > own => problems.push(format!(
                        "src/{}:{}: `{module}` uses `{used}`, a layer above it",
                        rel.display(),
                        n + 1
                    )),
                    // Items re-exported at the crate root (`crate::Result`) are not modules.
                    _ => {}
                }
            }
        }
    }
    assert!(
        problems.is_empty(),
        "layer rule broken:\n{}",
        problems.join("\n")
    );
}

#[test]
fn the_checker_sees_a_reference_and_skips_comments() {
    assert_eq!(
        crate_refs("use crate::gpu::Gpu; // crate::train"),
        vec!["gpu"]
    );
    assert_eq!(
        crate_refs("let x = crate::eval::observe(a, crate::scene::X);"),
        vec!["eval", "scene"]
    );
    assert!(crate_refs("/// see crate::train").is_empty());
}
