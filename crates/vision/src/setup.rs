//! Set-up files: camera, board, mounting and obstacles of an experiment, as data
//! (`assets/setups/paper_setups.toml` holds the paper's five).
//!
//! Every transform is a field named after the frames it maps, `a_from_b` meaning
//! p_in_a = T p_in_b, so the reading of the paper's T_from^to is stated in the file. Each
//! configuration takes one of two spellings for the camera and one for the board:
//!
//! | `mounting` | camera | board |
//! |---|---|---|
//! | `eye_to_hand` | `camera_from_base` or `base_from_camera` | `tool_from_board` or `board_from_tool` |
//! | `eye_in_hand` | `camera_from_tool` or `tool_from_camera` | `base_from_board` or `board_from_base` |

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Vector3};
use serde::Deserialize;
use vs_robot::{CameraMounting, RobotModel};

use crate::error::{parse_toml, positive, read_file};
use crate::{
    Board, BoxObstacle, Camera, Mounting, OcclusionScene, Rig, RotationNote, TransformSpec,
    VisionError,
};

/// One experiment's geometry, validated.
#[derive(Clone, Debug)]
pub struct Setup {
    /// Label.
    pub name: String,
    /// The camera (loaded from the file the set-up names).
    pub camera: Camera,
    /// The board (loaded from the file the set-up names).
    pub board: Board,
    /// Mounting, in the canonical directions of [`Mounting`].
    pub mounting: Mounting,
    /// Static obstacles.
    pub obstacles: Vec<BoxObstacle>,
    /// Free-text note from the file (the reading chosen and why).
    pub note: String,
    /// What was done to the rotations: (field, note), one per transform.
    pub rotation_notes: Vec<(String, RotationNote)>,
}

impl Setup {
    /// The rig of this set-up on `robot`.
    pub fn rig(&self, robot: RobotModel) -> Rig {
        Rig::new(
            robot,
            self.camera.clone(),
            self.board.clone(),
            self.mounting,
        )
    }

    /// The occlusion scene of this set-up on `robot`, with its obstacles.
    pub fn scene(&self, robot: RobotModel) -> OcclusionScene {
        OcclusionScene::new(self.rig(robot), self.obstacles.clone())
    }
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum RawKind {
    EyeToHand,
    EyeInHand,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacle {
    name: String,
    base_from_box: TransformSpec,
    half_extents: [f64; 3],
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSetup {
    name: String,
    camera: PathBuf,
    board: PathBuf,
    mounting: RawKind,
    #[serde(default)]
    note: String,
    camera_from_base: Option<TransformSpec>,
    base_from_camera: Option<TransformSpec>,
    camera_from_tool: Option<TransformSpec>,
    tool_from_camera: Option<TransformSpec>,
    tool_from_board: Option<TransformSpec>,
    board_from_tool: Option<TransformSpec>,
    base_from_board: Option<TransformSpec>,
    board_from_base: Option<TransformSpec>,
    #[serde(default)]
    obstacles: Vec<RawObstacle>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSetupFile {
    setup: Vec<RawSetup>,
}

/// Loads every `[[setup]]` of a set-up file; camera and board paths are relative to the file.
pub fn load_setups(path: impl AsRef<Path>) -> Result<Vec<Setup>, VisionError> {
    let path = path.as_ref();
    let src = path.display().to_string();
    let raw: RawSetupFile = parse_toml(&read_file(path)?, &src)?;
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    raw.setup
        .iter()
        .enumerate()
        .map(|(i, s)| convert(s, &format!("setup[{i}]"), &src, dir))
        .collect()
}

/// Picks the one transform of a pair (`direct` is a_from_b, `inverse` is b_from_a) and returns
/// a_from_b; errors name the fields.
fn one_of(
    src: &str,
    prefix: &str,
    (direct_name, direct): (&str, &Option<TransformSpec>),
    (inverse_name, inverse): (&str, &Option<TransformSpec>),
    notes: &mut Vec<(String, RotationNote)>,
) -> Result<Isometry3<f64>, VisionError> {
    match (direct, inverse) {
        (Some(t), None) => {
            let field = format!("{prefix}.{direct_name}");
            let (iso, note) = t.to_isometry(src, &field)?;
            notes.push((field, note));
            Ok(iso)
        }
        (None, Some(t)) => {
            let field = format!("{prefix}.{inverse_name}");
            let (iso, note) = t.to_isometry(src, &field)?;
            notes.push((field, note));
            Ok(iso.inverse())
        }
        (Some(_), Some(_)) => Err(VisionError::invalid(
            src,
            format!("{prefix}.{direct_name}"),
            format!("give either `{direct_name}` or `{inverse_name}`, not both"),
        )),
        (None, None) => Err(VisionError::invalid(
            src,
            format!("{prefix}.{direct_name}"),
            format!("missing: give `{direct_name}` or `{inverse_name}`"),
        )),
    }
}

fn forbid(
    src: &str,
    prefix: &str,
    kind: &str,
    fields: &[(&str, &Option<TransformSpec>)],
) -> Result<(), VisionError> {
    for (name, v) in fields {
        if v.is_some() {
            return Err(VisionError::invalid(
                src,
                format!("{prefix}.{name}"),
                format!("does not belong in an `{kind}` set-up"),
            ));
        }
    }
    Ok(())
}

fn convert(s: &RawSetup, prefix: &str, src: &str, dir: &Path) -> Result<Setup, VisionError> {
    let camera = Camera::from_toml_file(dir.join(&s.camera))?;
    let board = Board::from_toml_file(dir.join(&s.board))?;
    let mut notes = Vec::new();
    let mounting = match s.mounting {
        RawKind::EyeToHand => {
            forbid(
                src,
                prefix,
                "eye_to_hand",
                &[
                    ("camera_from_tool", &s.camera_from_tool),
                    ("tool_from_camera", &s.tool_from_camera),
                    ("base_from_board", &s.base_from_board),
                    ("board_from_base", &s.board_from_base),
                ],
            )?;
            Mounting {
                kind: CameraMounting::EyeToHand,
                fixed: one_of(
                    src,
                    prefix,
                    ("camera_from_base", &s.camera_from_base),
                    ("base_from_camera", &s.base_from_camera),
                    &mut notes,
                )?,
                board: one_of(
                    src,
                    prefix,
                    ("tool_from_board", &s.tool_from_board),
                    ("board_from_tool", &s.board_from_tool),
                    &mut notes,
                )?,
            }
        }
        RawKind::EyeInHand => {
            forbid(
                src,
                prefix,
                "eye_in_hand",
                &[
                    ("camera_from_base", &s.camera_from_base),
                    ("base_from_camera", &s.base_from_camera),
                    ("tool_from_board", &s.tool_from_board),
                    ("board_from_tool", &s.board_from_tool),
                ],
            )?;
            Mounting {
                kind: CameraMounting::EyeInHand,
                fixed: one_of(
                    src,
                    prefix,
                    ("camera_from_tool", &s.camera_from_tool),
                    ("tool_from_camera", &s.tool_from_camera),
                    &mut notes,
                )?,
                board: one_of(
                    src,
                    prefix,
                    ("base_from_board", &s.base_from_board),
                    ("board_from_base", &s.board_from_base),
                    &mut notes,
                )?,
            }
        }
    };
    let obstacles = s
        .obstacles
        .iter()
        .enumerate()
        .map(|(j, o)| {
            let field = format!("{prefix}.obstacles[{j}]");
            let (base_from_box, note) = o
                .base_from_box
                .to_isometry(src, &format!("{field}.base_from_box"))?;
            notes.push((format!("{field}.base_from_box"), note));
            for (k, &h) in o.half_extents.iter().enumerate() {
                positive(src, &format!("{field}.half_extents[{k}]"), h)?;
            }
            Ok(BoxObstacle {
                name: o.name.clone(),
                base_from_box,
                half_extents: Vector3::from(o.half_extents),
            })
        })
        .collect::<Result<_, VisionError>>()?;
    Ok(Setup {
        name: s.name.clone(),
        camera,
        board,
        mounting,
        obstacles,
        note: s.note.clone(),
        rotation_notes: notes,
    })
}
