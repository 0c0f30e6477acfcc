//! No code: this crate only turns on, in the `testbed` binary's dependency graph, the features
//! that the tests' dev-dependencies turn on, so that `cargo run --bin testbed` and
//! `cargo test --workspace` share every dependency artifact (see its Cargo.toml).
