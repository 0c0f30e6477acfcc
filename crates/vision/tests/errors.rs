//! Bad camera, board, set-up and sensor data give errors that name the file and the field;
//! nothing panics.

mod common;

use common::*;
use vs_vision::{
    Board, Camera, RotationError, SensorConfig, VisionError, load_setups, rotation_from_rows,
};

const GOOD_CAMERA: &str = r#"
name = "test"
width = 640
height = 480
fx = 800.0
fy = 800.0
u0 = 320.0
v0 = 240.0
"#;

fn camera_err(name: &str, text: &str) -> (String, String) {
    let path = temp_file(name, text);
    let err = Camera::from_toml_file(&path).expect_err("must be refused");
    let msg = err.to_string();
    println!("{msg}");
    assert!(msg.contains(name), "message does not name the file: {msg}");
    (msg, path.display().to_string())
}

#[test]
fn good_camera_files_load() {
    let path = temp_file("good_cam.toml", GOOD_CAMERA);
    let c = Camera::from_toml_file(path).unwrap();
    assert_eq!(
        (c.width, c.height, c.skew, c.distortion),
        (640, 480, 0.0, None)
    );
    for f in ["cameras/c310.toml", "cameras/c920.toml"] {
        let c = Camera::from_toml_file(asset(f)).unwrap();
        assert_eq!((c.width, c.height), (640, 480));
        assert!(c.contains_pixel(&nalgebra::Point2::new(c.u0, c.v0)));
    }
}

#[test]
fn bad_camera_files_name_file_and_field() {
    let cases: &[(&str, String, &str)] = &[
        (
            "cam_neg_fx.toml",
            GOOD_CAMERA.replace("fx = 800.0", "fx = -800.0"),
            "`fx`",
        ),
        (
            "cam_zero_fy.toml",
            GOOD_CAMERA.replace("fy = 800.0", "fy = 0.0"),
            "`fy`",
        ),
        (
            "cam_nan_fx.toml",
            GOOD_CAMERA.replace("fx = 800.0", "fx = nan"),
            "`fx`",
        ),
        (
            "cam_u0_out.toml",
            GOOD_CAMERA.replace("u0 = 320.0", "u0 = 700.0"),
            "`u0`",
        ),
        (
            "cam_v0_neg.toml",
            GOOD_CAMERA.replace("v0 = 240.0", "v0 = -1.0"),
            "`v0`",
        ),
        (
            "cam_width0.toml",
            GOOD_CAMERA.replace("width = 640", "width = 0"),
            "`width`",
        ),
        (
            "cam_unknown.toml",
            format!("{GOOD_CAMERA}focal = 3.0\n"),
            "focal",
        ),
        (
            "cam_missing.toml",
            GOOD_CAMERA.replace("fy = 800.0\n", ""),
            "fy",
        ),
        (
            "cam_type.toml",
            GOOD_CAMERA.replace("fx = 800.0", "fx = \"big\""),
            "fx",
        ),
        (
            "cam_neg_width.toml",
            GOOD_CAMERA.replace("width = 640", "width = -640"),
            "width",
        ),
        (
            "cam_dist.toml",
            format!("{GOOD_CAMERA}[distortion]\nk1 = inf\n"),
            "`distortion.k1`",
        ),
        (
            "cam_dist_unknown.toml",
            format!("{GOOD_CAMERA}[distortion]\nk4 = 0.1\n"),
            "k4",
        ),
    ];
    for (name, text, field) in cases {
        let (msg, _) = camera_err(name, text);
        assert!(
            msg.contains(field),
            "{name}: message does not name {field}: {msg}"
        );
    }
    let missing = Camera::from_toml_file("/nonexistent/dir/cam.toml").unwrap_err();
    assert!(matches!(missing, VisionError::Io { .. }));
    assert!(missing.to_string().contains("/nonexistent/dir/cam.toml"));
}

const GOOD_BOARD: &str = r#"
name = "b"
[[features]]
name = "red"
colour = [255, 0, 0]
position = [0.125, 0.0, 0.185]
[[features]]
name = "green"
colour = [0, 255, 0]
position = [0.025, 0.0, 0.025]
[body]
x = [-0.025, 0.175]
z = [-0.025, 0.235]
thickness = 0.005
front = "-y"
"#;

#[test]
fn bad_board_files_name_file_and_field() {
    Board::from_toml_file(temp_file("good_board.toml", GOOD_BOARD)).unwrap();
    let b = Board::from_toml_file(asset("boards/colour_board.toml")).unwrap();
    assert_eq!(b.features.len(), 4);
    let cases: &[(&str, String, &str)] = &[
        ("board_offplane.toml", GOOD_BOARD.replace("[0.125, 0.0, 0.185]", "[0.125, 0.01, 0.185]"), "`features[0].position`"),
        ("board_outside.toml", GOOD_BOARD.replace("[0.025, 0.0, 0.025]", "[0.3, 0.0, 0.025]"), "`features[1].position`"),
        ("board_dup.toml", GOOD_BOARD.replace("name = \"green\"", "name = \"red\""), "`features[1].name`"),
        ("board_range.toml", GOOD_BOARD.replace("x = [-0.025, 0.175]", "x = [0.175, -0.025]"), "`body.x`"),
        ("board_thick.toml", GOOD_BOARD.replace("thickness = 0.005", "thickness = 0.0"), "`body.thickness`"),
        ("board_front.toml", GOOD_BOARD.replace("front = \"-y\"", "front = \"z\""), "front"),
        ("board_unknown.toml", GOOD_BOARD.replace("thickness = 0.005", "thickness = 0.005\ncolor = 1"), "color"),
        ("board_colour.toml", GOOD_BOARD.replace("[255, 0, 0]", "[256, 0, 0]"), "colour"),
        ("board_nofeat.toml", "name = \"b\"\nfeatures = []\n[body]\nx = [0.0, 1.0]\nz = [0.0, 1.0]\nthickness = 0.01\nfront = \"+y\"\n".into(), "`features`"),
    ];
    for (name, text, field) in cases {
        let err = Board::from_toml_file(temp_file(name, text)).expect_err(name);
        let msg = err.to_string();
        println!("{msg}");
        assert!(
            msg.contains(name),
            "{name}: message does not name the file: {msg}"
        );
        assert!(
            msg.contains(field),
            "{name}: message does not name {field}: {msg}"
        );
    }
}

#[test]
fn rotations_to_two_decimals_are_reorthonormalised_and_bad_ones_refused() {
    // The paper's T_b^c[1] as corrected: accepted, re-orthonormalised, and said so.
    let (r, note) =
        rotation_from_rows([[0.71, 0.71, 0.0], [0.0, 0.0, -1.0], [-0.71, 0.71, 0.0]]).unwrap();
    assert!(
        note.reorthonormalised && note.deviation > 0.008 && note.deviation < 0.009,
        "{note:?}"
    );
    assert!((r.matrix().transpose() * r.matrix() - nalgebra::Matrix3::identity()).norm() < 1e-14);
    assert!((r.matrix().determinant() - 1.0).abs() < 1e-14);
    assert!(note.max_entry_change < 0.01, "{note}");
    println!("T_b^c[1]: {note}");
    // An exact rotation is left alone.
    let (_, note) =
        rotation_from_rows([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]).unwrap();
    assert!(!note.reorthonormalised);
    // The paper's misprint (third row −0.71, −0.71, 0) is not a rotation.
    let e =
        rotation_from_rows([[0.71, 0.71, 0.0], [0.0, 0.0, -1.0], [-0.71, -0.71, 0.0]]).unwrap_err();
    assert!(matches!(e, RotationError::NotOrthonormal { .. }), "{e}");
    // A reflection is refused even though RᵀR = I.
    let e = rotation_from_rows([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]).unwrap_err();
    assert!(matches!(e, RotationError::Reflection { .. }), "{e}");
    let e =
        rotation_from_rows([[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).unwrap_err();
    assert!(
        matches!(e, RotationError::NotFinite { row: 0, col: 0, .. }),
        "{e}"
    );
}

fn setup_file(name: &str, body: &str) -> std::path::PathBuf {
    let cams = asset("cameras/c310.toml").display().to_string();
    let board = asset("boards/colour_board.toml").display().to_string();
    temp_file(
        name,
        &format!("[[setup]]\nname = \"s\"\ncamera = \"{cams}\"\nboard = \"{board}\"\n{body}"),
    )
}

#[test]
fn bad_setups_name_file_and_field() {
    let t = "{ rotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]], translation = [0, 0, 0] }";
    let ok = setup_file(
        "setup_ok.toml",
        &format!("mounting = \"eye_in_hand\"\ncamera_from_tool = {t}\nboard_from_base = {t}\n"),
    );
    let s = load_setups(ok).unwrap();
    assert_eq!(s.len(), 1);
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "setup_misprint.toml",
            format!(
                "mounting = \"eye_to_hand\"\ncamera_from_base = {{ rotation = [[0.71, 0.71, 0], [0, 0, -1], [-0.71, -0.71, 0]], translation = [0.3, 0.55, 1.33] }}\nboard_from_tool = {t}\n"
            ),
            "`setup[0].camera_from_base.rotation`",
        ),
        (
            "setup_reflection.toml",
            format!(
                "mounting = \"eye_in_hand\"\ncamera_from_tool = {t}\nboard_from_base = {{ rotation = [[1, 0, 0], [0, 1, 0], [0, 0, -1]], translation = [0, 0, 0] }}\n"
            ),
            "`setup[0].board_from_base.rotation`",
        ),
        (
            "setup_nan.toml",
            format!(
                "mounting = \"eye_in_hand\"\ncamera_from_tool = {{ rotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]], translation = [0, nan, 0] }}\nboard_from_base = {t}\n"
            ),
            "`setup[0].camera_from_tool.translation[1]`",
        ),
        (
            "setup_both.toml",
            format!(
                "mounting = \"eye_in_hand\"\ncamera_from_tool = {t}\ntool_from_camera = {t}\nboard_from_base = {t}\n"
            ),
            "`setup[0].camera_from_tool`",
        ),
        (
            "setup_missing.toml",
            format!("mounting = \"eye_in_hand\"\ncamera_from_tool = {t}\n"),
            "`setup[0].base_from_board`",
        ),
        (
            "setup_wrong_kind.toml",
            format!(
                "mounting = \"eye_in_hand\"\ncamera_from_base = {t}\ncamera_from_tool = {t}\nboard_from_base = {t}\n"
            ),
            "`setup[0].camera_from_base`",
        ),
        (
            "setup_unknown.toml",
            format!(
                "mounting = \"eye_in_hand\"\ncamera_from_tool = {t}\nboard_from_base = {t}\nextra = 1\n"
            ),
            "extra",
        ),
        (
            "setup_kind.toml",
            format!("mounting = \"eye_on_hand\"\ncamera_from_tool = {t}\nboard_from_base = {t}\n"),
            "mounting",
        ),
        (
            "setup_short.toml",
            format!(
                "mounting = \"eye_in_hand\"\ncamera_from_tool = {{ rotation = [[1, 0, 0], [0, 1, 0]], translation = [0, 0, 0] }}\nboard_from_base = {t}\n"
            ),
            "rotation",
        ),
        (
            "setup_obstacle.toml",
            format!(
                "mounting = \"eye_in_hand\"\ncamera_from_tool = {t}\nboard_from_base = {t}\n[[setup.obstacles]]\nname = \"o\"\nbase_from_box = {t}\nhalf_extents = [0.1, -0.1, 0.1]\n"
            ),
            "`setup[0].obstacles[0].half_extents[1]`",
        ),
    ];
    for (name, text, field) in cases {
        let err = load_setups(setup_file(name, &text.replace("[[setup]]", ""))).expect_err(name);
        let msg = err.to_string();
        println!("{msg}");
        assert!(
            msg.contains(name),
            "{name}: message does not name the file: {msg}"
        );
        assert!(
            msg.contains(field),
            "{name}: message does not name {field}: {msg}"
        );
    }
    // A set-up naming a missing camera file reports that file.
    let p = temp_file(
        "setup_nocam.toml",
        &format!(
            "[[setup]]\nname = \"s\"\ncamera = \"no_such_camera.toml\"\nboard = \"x.toml\"\nmounting = \"eye_in_hand\"\ncamera_from_tool = {t}\nboard_from_base = {t}\n"
        ),
    );
    let msg = load_setups(p).unwrap_err().to_string();
    assert!(msg.contains("no_such_camera.toml"), "{msg}");
}

#[test]
fn bad_sensor_configs_name_the_field() {
    for (text, field) in [
        ("frame_rate_hz = 0.0", "`frame_rate_hz`"),
        ("frame_rate_hz = -30.0", "`frame_rate_hz`"),
        ("noise_sigma_px = -1.0", "`noise_sigma_px`"),
        ("noise_sigma_px = nan", "`noise_sigma_px`"),
        ("drop_probability = 1.0", "`drop_probability`"),
        ("drop_probability = -0.1", "`drop_probability`"),
        ("latency_frames = -1", "latency_frames"),
        ("fps = 30.0", "fps"),
    ] {
        let err = SensorConfig::from_toml_str(text, "scenario.toml [sensor]").unwrap_err();
        let msg = err.to_string();
        println!("{msg}");
        assert!(
            msg.contains("scenario.toml [sensor]") && msg.contains(field),
            "{msg}"
        );
    }
    let c = SensorConfig::from_toml_str("latency_frames = 2", "s").unwrap();
    assert_eq!((c.latency_frames, c.frame_rate_hz), (2, 30.0));
    let bad = SensorConfig {
        drop_probability: 2.0,
        ..Default::default()
    };
    assert!(vs_vision::CameraSensor::new(bad, 0).is_err());
}
