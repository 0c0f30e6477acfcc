//! The testbed: wires the robot model, plant, camera, controller and recorder of the paper's
//! Fig. 2 into runs, studies (Table 5, sweeps) and benchmarks. The `testbed` binary is a thin
//! command line over this library.
#![warn(missing_docs)]

pub mod trajectory;
