//! Recording for the IBUVS testbed.
//!
//! Two independent outputs:
//!
//! * [`RerunRecorder`]: a visual record of the run for the Rerun viewer (live viewer or `.rrd`
//!   file, or served from this process to a viewer elsewhere): robot, board, camera frustum, rays, the camera's image plane and time-series plots.
//!   It is for looking at a run, not for analysis; f64 values are cast to f32 for the 3D/2D data.
//! * [`TraceWriter`] and [`write_json_atomic`]: deterministic, bit-exact CSV/JSON traces that the
//!   analysis and the regression tests read.
//!
//! The data types ([`StaticScene`], [`SceneFrame`], [`SeriesFrame`], ...) keep callers free of
//! any Rerun type, so the simulation crates do not depend on the Rerun API.
#![warn(missing_docs)]

mod blueprint;
mod board_geometry;
mod camera_geometry;
mod camera_image;
mod convert;
mod error;
mod feature_view;
mod json;
mod link_shapes;
mod primitive;
mod rerun_recorder;
mod scene_frame;
mod series_frame;
mod serve;
mod sink;
mod static_scene;
mod trace_writer;

pub use board_geometry::BoardGeometry;
pub use camera_geometry::CameraGeometry;
pub use camera_image::{BlobView, CameraImage};
pub use error::RecorderError;
pub use feature_view::FeatureView;
pub use json::write_json_atomic;
pub use link_shapes::{LinkMesh, LinkShapes};
pub use primitive::Primitive;
pub use rerun_recorder::{DEFAULT_TRAIL_LENGTH, RerunRecorder, entity};
pub use scene_frame::SceneFrame;
pub use series_frame::SeriesFrame;
pub use serve::{DEFAULT_SERVE_MEMORY_LIMIT, DEFAULT_SERVE_PORT, ServeOptions};
pub use sink::RerunSink;
pub use static_scene::StaticScene;
pub use trace_writer::TraceWriter;
