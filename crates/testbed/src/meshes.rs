//! The URDF's visual meshes for the viewer (issue 14): `package://PKG/REST` is looked for as
//! `DIR/PKG/REST` (or `DIR/REST` when DIR is the package itself) in each folder of the mesh
//! path, as ROS resolves it; `file://` and plain names are taken beside the URDF. A format Rerun
//! cannot read (kinova-ros's Collada `.dae`) is replaced by a file of the same name that it can
//! (`.stl`, `.obj`, `.glb`, `.gltf`: kinova-ros ships an STL of every mesh, in the same frame
//! and in metres). The meshes are drawn only; the dynamics and the rendered camera use the
//! capsules.

use std::path::{Path, PathBuf};

use vs_recorder::LinkMesh;
use vs_robot::{RobotModel, VisualMesh};

/// File endings Rerun's `Asset3D` reads.
const READABLE: [&str; 4] = ["stl", "obj", "glb", "gltf"];

/// The folders `package://` names are looked for in: the CLI's `--mesh-path`, else the
/// `ROS_PACKAGE_PATH` a ROS user already has (colon-separated).
pub fn mesh_path(cli: &[PathBuf], ros_package_path: Option<&str>) -> Vec<PathBuf> {
    if !cli.is_empty() {
        return cli.to_vec();
    }
    ros_package_path
        .map(|p| {
            p.split(':')
                .filter(|s| !s.is_empty())
                .map(PathBuf::from)
                .collect()
        })
        .unwrap_or_default()
}

/// The files a URDF mesh name may be: where the name points, in the order tried.
fn candidates(filename: &str, urdf_dir: &Path, dirs: &[PathBuf]) -> Vec<PathBuf> {
    if let Some(rest) = filename.strip_prefix("package://") {
        let (pkg, rel) = rest.split_once('/').unwrap_or((rest, ""));
        let mut out = Vec::new();
        for d in dirs {
            out.push(d.join(pkg).join(rel));
            if d.file_name().is_some_and(|n| n == pkg) {
                out.push(d.join(rel));
            }
        }
        out
    } else {
        let p = Path::new(filename.strip_prefix("file://").unwrap_or(filename));
        vec![if p.is_absolute() {
            p.to_path_buf()
        } else {
            urdf_dir.join(p)
        }]
    }
}

/// `path` if Rerun reads it and it exists, else an existing file of the same stem that Rerun
/// reads (either case of the ending).
fn readable(path: &Path) -> Option<PathBuf> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_lowercase);
    if ext.as_deref().is_some_and(|e| READABLE.contains(&e)) && path.is_file() {
        return Some(path.to_path_buf());
    }
    READABLE
        .iter()
        .flat_map(|e| [e.to_string(), e.to_uppercase()])
        .map(|e| path.with_extension(e))
        .find(|p| p.is_file())
}

/// Where one visual mesh is drawn from, or the places looked in.
pub fn resolve(filename: &str, urdf_dir: &Path, dirs: &[PathBuf]) -> Result<PathBuf, Vec<PathBuf>> {
    let tried = candidates(filename, urdf_dir, dirs);
    tried.iter().find_map(|p| readable(p)).ok_or(tried)
}

/// Every link's meshes (link order) and a notice for the user when some are not drawn.
pub fn link_meshes(
    model: &RobotModel,
    urdf: &Path,
    dirs: &[PathBuf],
) -> (Vec<Vec<LinkMesh>>, Option<String>) {
    let urdf_dir = urdf.parent().unwrap_or(Path::new("."));
    let (mut missing, mut total) = (Vec::new(), 0usize);
    let meshes = model
        .links
        .iter()
        .map(|l| {
            l.visual
                .iter()
                .filter_map(|v: &VisualMesh| {
                    total += 1;
                    match resolve(&v.filename, urdf_dir, dirs) {
                        Ok(path) => Some(LinkMesh {
                            path,
                            link_from_mesh: v.link_from_mesh,
                            scale: v.scale,
                            rgba: v.rgba.map(|c| c.map(|x| (x * 255.0).round() as u8)),
                        }),
                        Err(tried) => {
                            missing.push((v.filename.clone(), tried));
                            None
                        }
                    }
                })
                .collect()
        })
        .collect();
    let notice = match missing.first() {
        None => None,
        Some(_) if dirs.is_empty() => Some(format!(
            "viewer: the URDF's {total} visual meshes are not drawn, only its capsules: give \
             --mesh-path DIR (a kinova-ros checkout, for package://kinova_description/…) or set \
             ROS_PACKAGE_PATH"
        )),
        Some((name, tried)) => Some(format!(
            "viewer: {} of the URDF's {total} visual meshes not found, those links drawn as \
             capsules only (first: {name}, looked for {})",
            missing.len(),
            tried
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )),
    };
    (meshes, notice)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn package_names_resolve_under_the_mesh_path_and_collada_falls_back_to_stl() {
        let root = std::env::temp_dir().join(format!("vs-meshes-{}", std::process::id()));
        let meshes = root.join("kinova-ros/kinova_description/meshes");
        std::fs::create_dir_all(&meshes).unwrap();
        std::fs::write(meshes.join("base.dae"), "collada").unwrap();
        std::fs::write(meshes.join("base.STL"), "stl").unwrap();
        std::fs::write(meshes.join("ring.obj"), "obj").unwrap();
        let urdf_dir = root.join("robot");
        let name = "package://kinova_description/meshes/base.dae";
        // The checkout, or the package folder itself, on the path.
        for dir in [
            root.join("kinova-ros"),
            root.join("kinova-ros/kinova_description"),
        ] {
            let got = resolve(name, &urdf_dir, &[root.join("elsewhere"), dir]).unwrap();
            assert_eq!(got, meshes.join("base.STL"));
        }
        let obj = "package://kinova_description/meshes/ring.obj";
        assert_eq!(
            resolve(obj, &urdf_dir, &[root.join("kinova-ros")]).unwrap(),
            meshes.join("ring.obj")
        );
        // Not on the path: the places looked in are reported.
        let tried = resolve(name, &urdf_dir, &[root.join("elsewhere")]).unwrap_err();
        assert_eq!(
            tried,
            [root.join("elsewhere/kinova_description/meshes/base.dae")]
        );
        assert!(resolve(name, &urdf_dir, &[]).unwrap_err().is_empty());
        // Plain names beside the URDF.
        std::fs::create_dir_all(&urdf_dir).unwrap();
        std::fs::write(urdf_dir.join("hand.stl"), "stl").unwrap();
        assert_eq!(
            resolve("hand.dae", &urdf_dir, &[]).unwrap(),
            urdf_dir.join("hand.stl")
        );
        assert_eq!(
            mesh_path(&[], Some("/a::/b")),
            [PathBuf::from("/a"), PathBuf::from("/b")]
        );
        assert_eq!(
            mesh_path(&[PathBuf::from("/c")], Some("/a")),
            [PathBuf::from("/c")]
        );
        std::fs::remove_dir_all(&root).unwrap();
    }
}
