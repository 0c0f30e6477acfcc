//! The camera with its faults: the sensor (frame clock, latency, drops, noise), the rendered
//! camera where the scenario asks for it, and the scenario's `occlusion`, `camera_freeze` and
//! `camera_drop` acting on what it captures and delivers. A faulted camera is still a camera.

use anyhow::{Result, anyhow};
use vs_scenario::FaultSpec;
use vs_vision::{CameraSensor, Frame, OcclusionScene, Visibility};

use crate::rendered::RenderedCamera;

/// What the camera did at one step.
pub struct Sensed {
    /// A frame was taken.
    pub captured: bool,
    /// Features that frame lost (not visible, occluded, lost by the tracker).
    pub lost: u64,
    /// The frame delivered, if one was.
    pub frame: Option<Frame>,
}

/// The sensor, the rendered camera (`sensor.kind = "rendered"`) and the camera faults.
#[derive(Clone)]
pub struct FaultedCamera {
    sensor: CameraSensor,
    /// A camera that observes on the control clock (`sensor.continuous`): a frame every this
    /// many physics steps; `None`: the sensor's own frame clock.
    clock_steps: Option<u64>,
    rendered: Option<RenderedCamera>,
    specs: Vec<FaultSpec>,
    /// Pixels of the last frame delivered while not frozen (what a freeze repeats).
    last_live: Option<Vec<Option<[f64; 2]>>>,
    /// Frames that arrived frozen, and frames withheld by a drop.
    frozen_frames: u64,
    withheld_frames: u64,
}

impl FaultedCamera {
    /// The camera of a run with these (checked) faults; `clock_steps`: see [`Self::sense`].
    pub fn new(
        sensor: CameraSensor,
        clock_steps: Option<u64>,
        rendered: Option<RenderedCamera>,
        specs: &[FaultSpec],
    ) -> Self {
        Self {
            sensor,
            clock_steps,
            rendered,
            specs: specs.to_vec(),
            last_live: None,
            frozen_frames: 0,
            withheld_frames: 0,
        }
    }

    /// The sensor's timing, noise and random stream.
    pub fn sensor(&self) -> &CameraSensor {
        &self.sensor
    }

    /// The rendered camera (renderer, tracker, last frame), `None` for the analytic one.
    pub fn rendered(&self) -> Option<&RenderedCamera> {
        self.rendered.as_ref()
    }

    /// Frames delivered frozen and frames withheld by a drop so far.
    pub fn frame_counts(&self) -> (u64, u64) {
        (self.frozen_frames, self.withheld_frames)
    }

    /// The camera at physics step `step` (time t): a frame taken when one is due (on the
    /// control clock, every `clock_steps` steps, for a continuous camera; else on the sensor's
    /// own frame clock) of the true `scene`
    /// at the plant's `q`, and the frame delivered at t, if any (withheld during a drop, the
    /// last live image during a freeze).
    pub fn sense(
        &mut self,
        (step, t): (u64, f64),
        scene: &OcclusionScene,
        q: &[f64],
        visibility: &mut Vec<Visibility>,
    ) -> Result<Sensed> {
        let captured = match self.clock_steps {
            Some(k) => step.is_multiple_of(k),
            None => self.sensor.due(t),
        };
        let lost = if captured {
            self.capture(t, scene, q, visibility)?
        } else {
            0
        };
        Ok(Sensed {
            captured,
            lost,
            frame: self.deliver(t),
        })
    }

    /// Occluded features marked not visible in the visibility about to be captured at t.
    fn occlude(&self, t: f64, visibility: &mut [Visibility]) {
        for f in &self.specs {
            if let FaultSpec::Occlusion { feature, .. } = *f
                && f.active(t)
                && let Some(v) = visibility.get_mut(feature - 1)
            {
                v.visible = false;
            }
        }
    }

    /// Captures a frame of the true `scene` at the plant's `q` at t: the occlusion rays into
    /// `visibility` (kept for the viewer), then the analytic projection or, rendered, the
    /// tracker's centroids in the image of the true scene; a fault's occlusion withholds the
    /// feature whatever the camera saw. Returns how many features the frame lost.
    fn capture(
        &mut self,
        t: f64,
        scene: &OcclusionScene,
        q: &[f64],
        visibility: &mut Vec<Visibility>,
    ) -> Result<u64> {
        *visibility = scene.visibility(q).map_err(|e| anyhow!("{e}"))?;
        let camera = scene.rig().camera();
        if let Some(cam) = self.rendered.as_mut() {
            let mut pixels = cam.capture(scene.rig(), q, t)?;
            let mut faulted = visibility.clone();
            faulted.iter_mut().for_each(|v| v.visible = true);
            self.occlude(t, &mut faulted);
            for (p, v) in pixels.iter_mut().zip(&faulted) {
                if !v.visible {
                    *p = None;
                }
            }
            self.sensor.capture_measured(t, camera, &pixels);
            Ok(pixels.iter().filter(|p| p.is_none()).count() as u64)
        } else {
            self.occlude(t, visibility);
            self.sensor.capture(t, camera, visibility);
            Ok(visibility.iter().filter(|v| !v.visible).count() as u64)
        }
    }

    /// The frame the sensor delivers at t (if any) as the controller gets it: withheld during
    /// a drop, with the last live image during a freeze.
    fn deliver(&mut self, t: f64) -> Option<Frame> {
        let mut frame = self.sensor.poll(t)?;
        let active = |k: &str| self.specs.iter().any(|f| f.kind() == k && f.active(t));
        if active("camera_drop") {
            self.withheld_frames += 1;
            return None;
        }
        if active("camera_freeze") {
            if let Some(live) = &self.last_live {
                frame.pixels.clone_from(live);
                self.frozen_frames += 1;
            } else {
                // Frozen before any image arrived: it stays this first one.
                self.last_live = Some(frame.pixels.clone());
            }
        } else {
            self.last_live = Some(frame.pixels.clone());
        }
        Some(frame)
    }
}
