//! Logging the rendered camera image with the tracked blobs (issue 14).

use rerun::{Boxes2D, Image, Points2D};

use super::entity::{BLOB_BOXES, BLOB_CENTROIDS, RENDERED_IMAGE, SIM_TIME};
use super::{HIDDEN_COLOR, Inner, RerunRecorder, feature_label};
use crate::{CameraImage, RecorderError};

impl RerunRecorder {
    /// Logs a rendered frame under the camera's pinhole (`world/camera/image/rendered`, drawn
    /// beneath the feature markers) and the tracker's blobs on it: a box and a centroid per
    /// blob, in the feature's colour when delivered, grey and labelled with the reason when
    /// lost. Fails when the byte count is not 3 × width × height.
    pub fn log_camera_image(&mut self, image: &CameraImage<'_>) -> Result<(), RecorderError> {
        match &mut self.inner {
            None => Ok(()),
            Some(inner) => inner.log_camera_image(image),
        }
    }
}

impl Inner {
    fn log_camera_image(&mut self, image: &CameraImage<'_>) -> Result<(), RecorderError> {
        let expected = 3 * image.width as usize * image.height as usize;
        if image.rgb.len() != expected {
            return Err(RecorderError::BadImage(format!(
                "camera image of {} × {} px needs {expected} RGB bytes, got {}",
                image.width,
                image.height,
                image.rgb.len()
            )));
        }
        self.rec.set_duration_secs(SIM_TIME, image.t);
        self.log_at(
            RENDERED_IMAGE,
            &Image::from_rgb24(image.rgb.to_vec(), [image.width, image.height])
                .with_draw_order(-10.0),
        )?;
        let colour = |b: &crate::BlobView| {
            if b.tracked {
                self.color(b.feature)
            } else {
                HIDDEN_COLOR
            }
        };
        let label = |b: &crate::BlobView| format!("{} {}", feature_label(b.feature), b.status);
        let boxed: Vec<_> = image.blobs.iter().filter(|b| b.bbox.is_some()).collect();
        self.log_at(
            BLOB_BOXES,
            &Boxes2D::from_mins_and_sizes(
                boxed.iter().map(|b| {
                    let [u0, _, v0, _] = b.bbox.unwrap_or_default();
                    [u0 as f32 - 0.5, v0 as f32 - 0.5]
                }),
                boxed.iter().map(|b| {
                    let [u0, u1, v0, v1] = b.bbox.unwrap_or_default();
                    [(u1 - u0) as f32, (v1 - v0) as f32]
                }),
            )
            .with_colors(boxed.iter().map(|b| colour(b)))
            .with_labels(boxed.iter().map(|b| label(b)))
            .with_draw_order(20.0),
        )?;
        let pointed: Vec<_> = image
            .blobs
            .iter()
            .filter_map(|b| b.centroid.map(|c| (b, [c.x as f32, c.y as f32])))
            .collect();
        self.log_at(
            BLOB_CENTROIDS,
            &Points2D::new(pointed.iter().map(|(_, p)| *p))
                .with_colors(pointed.iter().map(|(b, _)| colour(b)))
                .with_radii([1.5_f32])
                .with_draw_order(25.0),
        )?;
        Ok(())
    }
}
