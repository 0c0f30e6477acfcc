//! The references generated from the code (`testbed::docs`: the JSON Schemas in `schema/`, the
//! file-format and command-line references in `docs/reference/`) must be what the code makes
//! now. Rewrite them after a change with
//! `UPDATE_GENERATED=1 cargo test -p testbed --test generated_docs`.

use std::path::Path;

#[test]
fn the_generated_references_are_current() {
    let root = testbed::repo_root();
    let update = std::env::var_os("UPDATE_GENERATED").is_some();
    let mut stale = Vec::new();
    for g in testbed::docs::generated() {
        let path = root.join(g.path);
        let old = std::fs::read_to_string(&path).unwrap_or_default();
        if old == g.text {
            continue;
        }
        if update {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, &g.text).unwrap();
            eprintln!("rewrote {}", g.path);
        } else {
            stale.push(g.path);
        }
    }
    assert!(
        stale.is_empty(),
        "stale generated files: {stale:?}; rewrite them with \
         `UPDATE_GENERATED=1 cargo test -p testbed --test generated_docs`"
    );
}

/// The schema a shipped file should name on its first line, by what the file is.
fn expected_schema(text: &str, path: &Path, root: &Path) -> &'static str {
    let table: toml::Table =
        toml::from_str(text).unwrap_or_else(|e| panic!("{}: not TOML: {e}", path.display()));
    let rel = path.strip_prefix(root).unwrap();
    if rel.starts_with("benchmarks/controllers") || rel.starts_with("benchmarks/variants") {
        "controller.schema.json"
    } else if rel.starts_with("benchmarks") {
        "suite.schema.json"
    } else if table.get("study").and_then(toml::Value::as_str) == Some("discretization") {
        "discretization-study.schema.json"
    } else {
        let extends = table.contains_key("extends");
        let study = table.contains_key("study")
            || table.contains_key("groups")
            || table.contains_key("base") && !table.contains_key("robot");
        match (study, extends) {
            (true, true) => "study-overlay.schema.json",
            (true, false) => "study.schema.json",
            (false, true) => "scenario-overlay.schema.json",
            (false, false) => "scenario.schema.json",
        }
    }
}

fn toml_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().collect();
    entries.sort_by_key(|e| e.path());
    for e in entries {
        let p = e.path();
        if p.is_dir() {
            toml_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "toml") {
            out.push(p);
        }
    }
}

/// Every shipped scenario, study, suite and controller file names its schema on its first line,
/// taplo's directive with a path relative to the file, and the schema is there.
#[test]
fn every_shipped_file_names_its_schema() {
    let root = testbed::repo_root();
    let mut files = Vec::new();
    toml_files(&root.join("scenarios"), &mut files);
    toml_files(&root.join("benchmarks"), &mut files);
    assert!(files.len() > 20, "{files:?}");
    let mut wrong = Vec::new();
    for path in &files {
        let text = std::fs::read_to_string(path).unwrap();
        let want = expected_schema(&text, path, &root);
        let first = text.lines().next().unwrap_or("");
        let named = first.strip_prefix("#:schema ").map(str::trim);
        let ok = named.is_some_and(|n| {
            n.ends_with(&format!("/{want}"))
                && path.parent().unwrap().join(n).canonicalize().ok()
                    == root.join("schema").join(want).canonicalize().ok()
        });
        if !ok {
            wrong.push(format!(
                "{}: first line {first:?}, expected `#:schema <relative path>/schema/{want}`",
                path.display()
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
