//! Umbrella package of the IBUVS testbed workspace: it holds the top-level headless tests
//! (`tests/`) and benchmarks (`benches/`) and re-exports the crates.

pub use testbed;
pub use vs_control as control;
pub use vs_plant as plant;
pub use vs_recorder as recorder;
pub use vs_robot as robot;
pub use vs_scenario as scenario;
pub use vs_vision as vision;
