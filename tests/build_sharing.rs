//! Issue 12, the newcomer's wait: the README's test command (`cargo test --workspace`) must reuse
//! every dependency the run command (`cargo run --bin testbed`) built. A crate that the tests'
//! dev-dependencies build with more features is a second artifact, and everything above it
//! compiles again (rerun's tree: 8.5 minutes on 2 cores, measured). Checked on `cargo tree`'s
//! resolved features: every crate of the binary's graph appears in the tests' graph with the
//! same features. A failure names the crate and the features to add to
//! `crates/workspace-hack/Cargo.toml`.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// (package "name vX.Y.Z", its features) for every node of `cargo tree ARGS`.
fn features(args: &[&str]) -> BTreeSet<(String, String)> {
    let cargo = env!("CARGO");
    let out = Command::new(cargo)
        .arg("tree")
        .args(args)
        .args(["-f", "{p}|{f}", "--prefix", "none"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run `{cargo} tree`: {e}"));
    assert!(
        out.status.success(),
        "`cargo tree {args:?}` failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let (p, f) = l.trim_end_matches(" (*)").split_once('|')?;
            // Workspace crates print their path: "name v0.1.0 (/path)".
            let p = p.split(" (").next().unwrap_or(p).trim();
            Some((p.to_owned(), f.trim().to_owned()))
        })
        .collect()
}

#[test]
fn the_test_command_reuses_the_run_commands_dependencies() {
    let run = features(&["-p", "testbed", "-e", "normal,build"]);
    let test = features(&["--workspace", "-e", "normal,build,dev"]);
    let mut run_by_name: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (p, f) in &run {
        run_by_name.entry(p).or_default().push(f);
    }
    let variants: Vec<String> = test
        .difference(&run)
        .filter_map(|(p, f)| {
            run_by_name
                .get(p.as_str())
                .map(|r| format!("{p}: the tests build it with [{f}], the binary with {r:?}"))
        })
        .collect();
    let added = test
        .iter()
        .filter(|(p, _)| !run_by_name.contains_key(p.as_str()))
        .count();
    println!(
        "FIGURES binary's graph: {} crate builds; tests' graph: {} ({added} only for the tests); feature variants: {}",
        run.len(),
        test.len(),
        variants.len()
    );
    assert!(
        variants.is_empty(),
        "the test command would rebuild these shared crates (add the features to crates/workspace-hack/Cargo.toml):\n{}",
        variants.join("\n")
    );
}
