//! Issue 14: the URDF's `<visual>` meshes reach the model for the viewer: the MICO's are
//! kinova-ros's (file names, link frames, its carbon-fibre colour), a fixed child's mesh moves
//! into the link it is merged with, and a bad mesh element is an error naming the field.

use nalgebra::{Isometry3, Vector3};
use vs_robot::{RobotModel, RobotModelError};

#[test]
fn the_mico_urdf_names_kinova_ros_meshes_at_the_link_frames() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robots/mico/m1n6s200.urdf"
    );
    let m = RobotModel::from_urdf_file(path).unwrap();
    let names: Vec<Vec<&str>> = m
        .links
        .iter()
        .map(|l| {
            l.visual
                .iter()
                .map(|v| {
                    let stem = v.filename.rsplit('/').next().unwrap();
                    stem.strip_suffix(".dae").unwrap()
                })
                .collect()
        })
        .collect();
    assert_eq!(
        names,
        [
            vec!["base"],
            vec!["shoulder", "ring_big"],
            vec!["arm_mico", "ring_big"],
            vec!["forearm_mico", "ring_big"],
            vec!["wrist", "ring_small"],
            vec!["wrist", "ring_small"],
            vec!["hand_2finger", "ring_small"],
        ]
    );
    for l in &m.links {
        for v in &l.visual {
            assert!(
                v.filename
                    .starts_with("package://kinova_description/meshes/")
            );
            assert_eq!(v.link_from_mesh, Isometry3::identity());
            assert_eq!(v.scale, Vector3::repeat(1.0));
        }
        let rgba = l.visual[0].rgba.unwrap();
        assert!((rgba[0] - 0.792).abs() < 1e-3 && rgba[3] == 1.0, "{rgba:?}");
    }
}

fn two_links(visual: &str) -> String {
    let inertial = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;
    format!(
        r#"<robot name="t">
  <link name="base">{inertial}</link>
  <link name="plate">{inertial}{visual}</link>
  <link name="arm">{inertial}</link>
  <joint name="fix" type="fixed"><parent link="base"/><child link="plate"/>
    <origin xyz="0 0 0.5" rpy="0 0 1.5707963267948966"/></joint>
  <joint name="j1" type="revolute"><parent link="plate"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
</robot>"#
    )
}

#[test]
fn a_fixed_childs_mesh_moves_into_its_link_and_bad_meshes_are_named() {
    let visual = r#"<visual><origin xyz="0.1 0 0"/><geometry><mesh filename="plate.stl" scale="2 2 2"/></geometry></visual>"#;
    let m = RobotModel::from_urdf_str(&two_links(visual), "t.urdf").unwrap();
    assert_eq!(m.links.len(), 2);
    let v = &m.links[0].visual[0];
    assert_eq!(v.filename, "plate.stl");
    assert_eq!(v.scale, Vector3::repeat(2.0));
    // (0.1, 0, 0) in the plate, turned 90° about z and lifted 0.5 m: (0, 0.1, 0.5) in the base.
    let p = v.link_from_mesh.translation.vector;
    assert!((p - Vector3::new(0.0, 0.1, 0.5)).norm() < 1e-12, "{p}");
    assert!(m.links[1].visual.is_empty());

    for (bad, field) in [
        (
            r#"<visual><geometry><mesh filename="p.stl" scale="0 1 1"/></geometry></visual>"#,
            "visual/mesh/scale",
        ),
        (
            r#"<visual><geometry><mesh filename=" "/></geometry></visual>"#,
            "visual/mesh/filename",
        ),
        (
            r#"<visual><geometry><mesh filename="p.stl"/></geometry><material name="m"><color rgba="2 0 0 1"/></material></visual>"#,
            "visual/material/color",
        ),
    ] {
        match RobotModel::from_urdf_str(&two_links(bad), "t.urdf") {
            Err(e @ RobotModelError::BadNumber { .. }) => {
                let text = e.to_string();
                assert!(text.contains(field) && text.contains("t.urdf"), "{text}");
            }
            other => panic!("{field}: {other:?}"),
        }
    }
}
