//! `testbed`: run a scenario, list them, reproduce Table 5, sweep, benchmark
//! ([`testbed::cli::main_with`] with the shipped schemes).

fn main() {
    let registry = testbed::ControllerRegistry::shipped();
    match testbed::cli::main_with(&registry, std::env::args_os()) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}
