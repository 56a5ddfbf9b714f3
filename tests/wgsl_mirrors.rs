//! Every `#[repr(C)]` struct of `src/` — each one mirrors a WGSL struct (a
//! kernel's parameters or a storage array's element) — has its layout test,
//! `assert_mirrors_wgsl!(Name, …)` in the same file (`gpu/layout.rs`), so a
//! new mirrored struct cannot land without one.

use std::path::{Path, PathBuf};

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

/// The names of the `#[repr(C)]` structs declared in `text`.
fn repr_c_structs(text: &str) -> Vec<String> {
    let lines: Vec<&str> = text.lines().collect();
    let mut names = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        if line.trim() != "#[repr(C)]" {
            continue;
        }
        let declared = lines[i + 1..].iter().take(4).find_map(|l| {
            let l = l.trim_start();
            let rest = l
                .strip_prefix("pub(crate) struct ")
                .or_else(|| l.strip_prefix("pub struct "))
                .or_else(|| l.strip_prefix("struct "))?;
            Some(rest.split([' ', '{', '(', '<']).next().unwrap().to_string())
        });
        names.push(
            declared.unwrap_or_else(|| panic!("#[repr(C)] on line {} is not on a struct", i + 1)),
        );
    }
    names
}

#[test]
fn every_repr_c_struct_has_its_wgsl_layout_test() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&root, &mut files);
    let mut structs = 0;
    let mut missing = Vec::new();
    for file in files {
        // The checker's own examples.
        if file.ends_with("gpu/layout.rs") {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        // rustfmt may break a call over lines.
        let squeezed: String = text.split_whitespace().collect();
        for name in repr_c_structs(&text) {
            structs += 1;
            if !squeezed.contains(&format!("assert_mirrors_wgsl!({name},")) {
                missing.push(format!("{}: {name}", file.display()));
            }
        }
    }
    assert!(
        structs >= 30,
        "found only {structs} #[repr(C)] structs: is the scan broken?"
    );
    assert!(
        missing.is_empty(),
        "#[repr(C)] structs without an assert_mirrors_wgsl! test in their file:\n  {}",
        missing.join("\n  ")
    );
}

#[test]
fn the_scan_finds_structs_in_each_spelling() {
    let text = "#[repr(C)]\n#[derive(Clone, Copy)]\npub(crate) struct A {\n}\n#[repr(C)]\nstruct B(u32);\n";
    assert_eq!(repr_c_structs(text), ["A", "B"]);
}
