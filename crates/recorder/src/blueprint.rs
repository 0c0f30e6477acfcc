//! The default viewer layout sent with every recording.
//!
//! rerun 0.36.3 has the blueprint API in Rust (`rerun::blueprint`, no extra feature needed),
//! so the layout is built here and sent, active, when the recording opens.

use rerun::blueprint::{
    Blueprint, Horizontal, Spatial2DView, Spatial3DView, Tabs, TimePanel, TimeSeriesView, Vertical,
};

use crate::entity::{IMAGE, SIM_TIME, WORLD};

/// 3D world + camera image on the left; error, joint, depth, estimate and
/// Lyapunov plots on the right.
pub(crate) fn default_blueprint() -> Blueprint {
    let left = Vertical::new([
        Spatial3DView::new("World").with_origin(WORLD).into(),
        Spatial2DView::new("Camera image").with_origin(IMAGE).into(),
    ])
    .with_row_shares([0.6, 0.4]);

    let right = Vertical::new([
        TimeSeriesView::new("Pixel error")
            .with_origin("series/error")
            .into(),
        Tabs::new([
            TimeSeriesView::new("q")
                .with_origin("series/joints/q")
                .into(),
            TimeSeriesView::new("dq")
                .with_origin("series/joints/dq")
                .into(),
            TimeSeriesView::new("tau")
                .with_origin("series/joints/tau")
                .into(),
        ])
        .into(),
        Tabs::new([
            TimeSeriesView::new("Depths")
                .with_origin("series/depth")
                .into(),
            TimeSeriesView::new("Estimates")
                .with_origin("series/estimates")
                .into(),
            TimeSeriesView::new("Lyapunov")
                .with_origin("series/lyapunov")
                .into(),
            TimeSeriesView::new("Extra")
                .with_origin("series/extra")
                .into(),
        ])
        .into(),
    ]);

    Blueprint::new(Horizontal::new([left.into(), right.into()]).with_column_shares([0.55, 0.45]))
        .with_time_panel(TimePanel::new().with_timeline(SIM_TIME))
}
