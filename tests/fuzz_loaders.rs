//! Issue 7: deterministic mutation fuzzing of the scenario and URDF loaders, short enough for CI.
//!
//! Seeds come from the corpus kept in the repository (`tests/fuzz_corpus/scenarios/*.toml`:
//! the real scenarios, some of `tests/bad_scenarios/` and a few extra valid files;
//! `tests/fuzz_corpus/urdf/*.urdf`: the MICO, some of `tests/data/bad_urdf/` and an extra valid
//! chain). Each mutant is one to six text mutations of a seed (byte and bit flips, truncation,
//! line deletion, duplication and moves, numbers swapped for NaN, ±inf, −1, 1e308, huge
//! integers, strings or arrays, strings swapped for other paths and names, keys, attributes and
//! elements deleted, unknown keys and elements added, values nested, lines spliced in from other
//! seeds), drawn from a ChaCha8 stream seeded by (FUZZ_SEED, iteration), so any failure
//! reproduces from the two numbers it prints.
//!
//! Every mutant goes through the real loaders, each under `catch_unwind`:
//! - scenarios: `vs_scenario::load` (from a file in a temporary copy of the repository layout, so
//!   that relative asset paths resolve to copies of `assets/`), `vs_scenario::parse` on the same
//!   text, `vs_scenario::list`, `testbed::study::Table5::load`, and `testbed::Models::build` on
//!   whatever loads (which reads the URDF, camera and board files the mutant names);
//! - URDF: `RobotModel::from_urdf_file` and `RobotModel::from_urdf_str`.
//!
//! Asserted: no panic; every error names the file (or the label given to the string loader);
//! every accepted input yields finite, valid values (checked where cheap); the path and string
//! loaders agree. The process's working directory is the temporary root while the scenario
//! loaders run (Table 5 resolves a `base` given as a path against it), and a mutant that names
//! an absolute path or one with `..` is not followed into the loaders that read asset files.
//!
//! FUZZ_ITERS (default 2000) sets the mutants per loader family, FUZZ_SEED (default 2020) the
//! stream, FUZZ_FROM (default 0) the first iteration: `FUZZ_SEED=S FUZZ_FROM=N FUZZ_ITERS=1`
//! replays one case. Failing inputs are saved under `$CARGO_TARGET_TMPDIR/fuzz_failures/`.

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vs_robot::{CollisionShape, JointKind, RobotModel};

/// The scenario compiled (its controller built with it): what a run needs before its first
/// step.
fn runnable(l: &vs_scenario::LoadedScenario) -> anyhow::Result<testbed::Models> {
    testbed::Models::build(l)
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn env_u64(name: &str, default: u64) -> u64 {
    match std::env::var(name) {
        Ok(v) => v
            .parse()
            .unwrap_or_else(|_| panic!("{name} must be an integer, got {v:?}")),
        Err(_) => default,
    }
}

/// Seed files of one corpus directory, sorted by name.
fn corpus(dir: &str, ext: &str) -> Vec<(String, Vec<u8>)> {
    let dir = repo().join("tests/fuzz_corpus").join(dir);
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    out.sort();
    assert!(
        out.len() >= 5,
        "{}: only {} seeds",
        dir.display(),
        out.len()
    );
    out
}

// ---------------------------------------------------------------------------------------------
// Mutations.

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Toml,
    Xml,
}

/// Numbers a mutant may carry: non-finite, out of range, overflowing, not numbers at all.
const TOML_NUMBERS: &[&str] = &[
    "nan",
    "-nan",
    "+nan",
    "inf",
    "-inf",
    "+inf",
    "-1",
    "0",
    "-0.0",
    "1",
    "2",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "5e-324",
    "1e-320",
    "1e999",
    "9223372036854775807",
    "-9223372036854775808",
    "9223372036854775808",
    "18446744073709551616",
    "99999999999999999999999999999",
    "4294967296",
    "65",
    "100",
    "1000000",
    "0x7fffffffffffffff",
    "0b101",
    "0o17",
    "1_000",
    "1__0",
    ".5",
    "5.",
    "1e",
    "--1",
    "\"1\"",
    "\"nan\"",
    "\"\"",
    "true",
    "[]",
    "[1]",
    "[nan, inf]",
    "{}",
    "1979-05-27T07:32:00Z",
    "07:32:00",
];

const XML_NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "infinity",
    "-1",
    "0",
    "-0",
    "1",
    "1e308",
    "-1e308",
    "1e999",
    "5e-324",
    "",
    " ",
    "abc",
    "1 2",
    "1 2 3 4",
    "0 0 0",
    "99999999999999999999",
    "0x10",
    "1,5",
    "+",
    "-",
    "1e",
    "&amp;",
    "&#0;",
    "]]>",
];

/// Strings a mutant may carry: other asset paths (all relative, inside the temporary root),
/// directories, missing files, enum names, empty, long and odd text.
const TOML_STRINGS: &[&str] = &[
    "",
    "x",
    "assets/robots/mico/m1n6s200.urdf",
    "assets/cameras/c310.toml",
    "assets/cameras/c920.toml",
    "assets/boards/colour_board.toml",
    "assets/setups/paper_setups.toml",
    "assets/robots/mico/mdh.toml",
    "scenarios/eth_cam2.toml",
    "scenarios/table5.toml",
    "scenarios/fuzz_mutant.toml",
    "assets",
    "assets/",
    "scenarios",
    "assets/cameras/missing.toml",
    "eth_cam2",
    "eih_pose1",
    "table5",
    "fuzz_mutant",
    "no_such_scenario",
    "eye_in_hand",
    "eye_to_hand",
    "ibuvs",
    "calibrated_ibvs",
    "broyden",
    "constant",
    "adaptive",
    "image_plane",
    "normal",
    "IBUVS-A",
    "é🦀\u{202e}",
    "\\u0000",
    "a\\nb",
    "\\\\",
];

const XML_STRINGS: &[&str] = &[
    "",
    "x",
    "revolute",
    "continuous",
    "prismatic",
    "fixed",
    "floating",
    "planar",
    "package://m/x.stl",
    "assets/robots/mico/m1n6s200.urdf",
    "é🦀",
    "&lt;",
    "&bogus;",
    "\u{0}",
];

/// Keys and elements a mutant may add.
const TOML_INSERTS: &[&str] = &[
    "fuzz_unknown = 1\n",
    "fuzz_unknown = { a = [1, 2], b = \"x\" }\n",
    "[fuzz_unknown]\nx = 1\n",
    "[[fuzz_unknown]]\nx = 1\n",
    "\"quoted key\" = 1\n",
    "a.b.c = 1\n",
    "kind = \"eye_in_hand\"\n",
    "kind = \"broyden\"\n",
    "study = \"table5\"\n",
    "base = \"eth_cam2\"\n",
    "[[obstacles]]\npose = [[1.0, 0.0, 0.0, 0.5], [0.0, 1.0, 0.0, 0.5], [0.0, 0.0, 1.0, 0.5]]\nhalf_extents = [0.1, 0.1, 0.1]\n",
    "[[groups]]\na_lambda = 0.6\naag = [0.6, 1.0, 1.0]\nf_lambda = 0.1\npaper_s = [3.854, 3.610, 3.993]\n",
    "initial_dq = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
    "features = [[0.0, 0.0, 0.0]]\n",
    "plane = { normal = [0.0, 0.0, 0.0] }\n",
    "[controller.scheme.gain]\nkind = \"adaptive\"\nlambda_inf = 0.1\nlambda_zero = 0.2\nslope_zero = 0.2\nerror_unit_px = 1.0\n",
];

const XML_INSERTS: &[&str] = &[
    "<fuzz_unknown a=\"1\"/>",
    "<link name=\"fuzz_extra\"/>",
    "<joint name=\"fuzz_j\" type=\"revolute\"><parent link=\"link_6\"/><child link=\"fuzz_extra\"/><limit lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"1\"/></joint>",
    "<inertial><mass value=\"1\"/><inertia ixx=\"1\" ixy=\"0\" ixz=\"0\" iyy=\"1\" iyz=\"0\" izz=\"1\"/></inertial>",
    "<collision><geometry><sphere radius=\"0\"/></geometry></collision>",
    "<collision><geometry><box size=\"1 1\"/></geometry></collision>",
    "<dynamics damping=\"-1\" friction=\"nan\"/>",
    "<origin xyz=\"1e308 1e308 1e308\"/>",
    "<axis xyz=\"0 0 0\"/>",
    "<!-- comment -->",
    "<![CDATA[ x ]]>",
    "<?pi x?>",
    "<!DOCTYPE robot [<!ENTITY e \"x\">]>",
    "&e;",
    "</robot>",
    "<robot name=\"second\">",
];

/// Byte spans of the lines of `b` (each with its newline).
fn lines(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &c) in b.iter().enumerate() {
        if c == b'\n' {
            out.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < b.len() {
        out.push((start, b.len()));
    }
    out
}

/// Spans of number-like tokens.
fn numbers(b: &[u8]) -> Vec<(usize, usize)> {
    let part = |c: u8| c.is_ascii_alphanumeric() || b"_.+-".contains(&c);
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit()
            || (b"+-.".contains(&b[i]) && b.get(i + 1).is_some_and(|c| c.is_ascii_digit()));
        let fresh = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && fresh {
            let s = i;
            while i < b.len() && part(b[i]) {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

/// Spans of the contents of double-quoted strings, quotes paired within each line.
fn strings(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for (s, e) in lines(b) {
        let q: Vec<usize> = (s..e).filter(|&i| b[i] == b'"').collect();
        for pair in q.chunks_exact(2) {
            out.push((pair[0] + 1, pair[1]));
        }
    }
    out
}

fn splice(b: &mut Vec<u8>, (s, e): (usize, usize), with: &[u8]) {
    b.splice(s..e, with.iter().copied());
}

fn pick<T: Copy>(rng: &mut ChaCha8Rng, v: &[T]) -> Option<T> {
    v.choose(rng).copied()
}

/// A random line boundary (start of a line, or the end).
fn boundary(rng: &mut ChaCha8Rng, b: &[u8]) -> usize {
    let l = lines(b);
    if l.is_empty() || rng.random_bool(0.05) {
        return b.len();
    }
    l[rng.random_range(0..l.len())].0
}

/// Applies one random mutation; returns its name.
fn mutate_once(
    b: &mut Vec<u8>,
    fmt: Format,
    donors: &[(String, Vec<u8>)],
    rng: &mut ChaCha8Rng,
) -> &'static str {
    let n = b.len();
    let op = rng.random_range(0..20);
    match op {
        0 if n > 0 => {
            let i = rng.random_range(0..n);
            b[i] = rng.random();
            "byte_flip"
        }
        1 if n > 0 => {
            let i = rng.random_range(0..n);
            b[i] ^= 1 << rng.random_range(0..8);
            "bit_flip"
        }
        2 => {
            let i = rng.random_range(0..=n);
            let c = *b"\"'[]{}=\n<>/\\\0#,.-e \t\r"
                .choose(rng)
                .expect("non-empty");
            let c = if rng.random_bool(0.1) { 0xC3 } else { c };
            b.insert(i, c);
            "insert_byte"
        }
        3 if n > 0 => {
            b.truncate(rng.random_range(0..n));
            "truncate"
        }
        4 | 5 => {
            if let Some(l) = pick(rng, &lines(b)) {
                splice(b, l, b"");
            }
            "delete_line"
        }
        6 => {
            if let Some((s, e)) = pick(rng, &lines(b)) {
                let line = b[s..e].to_vec();
                let at = if rng.random_bool(0.5) {
                    s
                } else {
                    boundary(rng, b)
                };
                splice(b, (at, at), &line);
            }
            "duplicate_line"
        }
        7 => {
            if let Some((s, e)) = pick(rng, &lines(b)) {
                let line = b[s..e].to_vec();
                splice(b, (s, e), b"");
                let at = boundary(rng, b);
                splice(b, (at, at), &line);
            }
            "move_line"
        }
        8 if n > 0 => {
            let s = rng.random_range(0..n);
            let e = (s + rng.random_range(1..64)).min(n);
            if rng.random_bool(0.5) {
                splice(b, (s, e), b"");
                "delete_range"
            } else {
                let chunk = b[s..e].to_vec();
                let at = rng.random_range(0..=b.len());
                splice(b, (at, at), &chunk);
                "duplicate_range"
            }
        }
        9..=11 => {
            let table = if fmt == Format::Toml {
                TOML_NUMBERS
            } else {
                XML_NUMBERS
            };
            if let Some(span) = pick(rng, &numbers(b)) {
                let with = pick(rng, table).expect("non-empty");
                splice(b, span, with.as_bytes());
            }
            "replace_number"
        }
        12 => {
            let spans = strings(b);
            if let Some(span) = pick(rng, &spans) {
                let with = if fmt == Format::Xml && rng.random_bool(0.5) {
                    // Another name or value of the same file: duplicate links, loops, branches.
                    let (s, e) = pick(rng, &spans).expect("non-empty");
                    b[s..e].to_vec()
                } else if rng.random_bool(0.03) {
                    vec![b'a'; 100_000]
                } else {
                    let table = if fmt == Format::Toml {
                        TOML_STRINGS
                    } else {
                        XML_STRINGS
                    };
                    pick(rng, table).expect("non-empty").as_bytes().to_vec()
                };
                splice(b, span, &with);
            }
            "replace_string"
        }
        13 => match fmt {
            Format::Toml => {
                let keys: Vec<_> = lines(b)
                    .into_iter()
                    .filter(|&(s, e)| {
                        let t = String::from_utf8_lossy(&b[s..e]);
                        let t = t.trim_start();
                        !t.starts_with('#') && !t.starts_with('[') && t.contains('=')
                    })
                    .collect();
                if let Some(l) = pick(rng, &keys) {
                    splice(b, l, b"");
                }
                "delete_key"
            }
            Format::Xml => {
                // An attribute ` key="value"`, or a whole element.
                if rng.random_bool(0.5) {
                    if let Some((s, e)) = pick(rng, &strings(b)) {
                        let mut k = s.saturating_sub(1);
                        while k > 0 && !b[k - 1].is_ascii_whitespace() && b[k - 1] != b'<' {
                            k -= 1;
                        }
                        splice(b, (k, (e + 1).min(b.len())), b"");
                    }
                    "delete_attribute"
                } else {
                    delete_element(b, rng);
                    "delete_element"
                }
            }
        },
        14 | 15 => {
            let table = if fmt == Format::Toml {
                TOML_INSERTS
            } else {
                XML_INSERTS
            };
            let with = pick(rng, table).expect("non-empty");
            let at = match fmt {
                Format::Toml => boundary(rng, b),
                Format::Xml => after_tag(b, rng),
            };
            splice(b, (at, at), with.as_bytes());
            if fmt == Format::Xml && rng.random_bool(0.3) {
                // An unknown attribute on a random tag.
                let at = after_tag(b, rng).saturating_sub(1);
                let at = if at > 0 && b[at - 1] == b'/' {
                    at - 1
                } else {
                    at
                };
                splice(b, (at, at), b" fuzz=\"1\"");
            }
            "insert_unknown"
        }
        16 | 17 => {
            nest(b, fmt, rng);
            "nest"
        }
        18 => {
            if let Some((_, donor)) = donors.choose(rng) {
                let dl = lines(donor);
                if !dl.is_empty() {
                    let i = rng.random_range(0..dl.len());
                    let j = (i + rng.random_range(1..10)).min(dl.len());
                    let chunk = donor[dl[i].0..dl[j - 1].1].to_vec();
                    let at = boundary(rng, b);
                    splice(b, (at, at), &chunk);
                }
            }
            "splice_donor"
        }
        _ => {
            // Swap two lines.
            let l = lines(b);
            if l.len() >= 2 {
                let i = rng.random_range(0..l.len() - 1);
                let (a, c) = (l[i], l[i + 1]);
                let (x, y) = (b[a.0..a.1].to_vec(), b[c.0..c.1].to_vec());
                splice(b, (a.0, c.1), &[y, x].concat());
            }
            "swap_lines"
        }
    }
}

/// The position just after a random `>`.
fn after_tag(b: &[u8], rng: &mut ChaCha8Rng) -> usize {
    let ends: Vec<usize> = (0..b.len()).filter(|&i| b[i] == b'>').collect();
    pick(rng, &ends).map_or(b.len(), |i| i + 1)
}

/// Deletes a random element `<name .../>` or `<name ...>...</name>`.
fn delete_element(b: &mut Vec<u8>, rng: &mut ChaCha8Rng) {
    let starts: Vec<usize> = (0..b.len().saturating_sub(1))
        .filter(|&i| b[i] == b'<' && b[i + 1].is_ascii_alphabetic())
        .collect();
    let Some(s) = pick(rng, &starts) else { return };
    let name_end = (s + 1..b.len())
        .find(|&i| !(b[i].is_ascii_alphanumeric() || b[i] == b'_'))
        .unwrap_or(b.len());
    let name = b[s + 1..name_end].to_vec();
    let Some(gt) = (s..b.len()).find(|&i| b[i] == b'>') else {
        return;
    };
    let end = if b[gt - 1] == b'/' {
        gt + 1
    } else {
        let close = [b"</".as_slice(), &name, b">"].concat();
        match b[gt..].windows(close.len()).position(|w| w == close) {
            Some(p) => gt + p + close.len(),
            None => gt + 1,
        }
    };
    splice(b, (s, end), b"");
}

/// Nests a value (TOML: arrays and inline tables, or a deep table header) or an element (XML).
fn nest(b: &mut Vec<u8>, fmt: Format, rng: &mut ChaCha8Rng) {
    // Mostly shallow; sometimes deep enough to overflow a recursive parser's stack (an XML
    // file nested 5000 deep aborted the process before urdf.rs refused depths above 128).
    let depth = if rng.random_bool(0.02) {
        rng.random_range(1000..=20_000)
    } else if rng.random_bool(0.2) {
        rng.random_range(8..=256)
    } else {
        rng.random_range(1..=3)
    };
    match fmt {
        Format::Toml => {
            let mut spans = numbers(b);
            spans.extend(strings(b).into_iter().map(|(s, e)| (s - 1, e + 1)));
            if rng.random_bool(0.15) {
                let at = boundary(rng, b);
                let header = format!("[{}]\nx = 1\n", vec!["t"; depth].join("."));
                splice(b, (at, at), header.as_bytes());
            } else if let Some((s, e)) = pick(rng, &spans) {
                let v = b[s..e].to_vec();
                let (open, close) = if rng.random_bool(0.5) {
                    ("[".repeat(depth), "]".repeat(depth))
                } else {
                    ("{ x = ".repeat(depth), " }".repeat(depth))
                };
                splice(b, (s, e), &[open.as_bytes(), &v, close.as_bytes()].concat());
            }
        }
        Format::Xml => {
            let (open, close) = ("<fuzz>".repeat(depth), "</fuzz>".repeat(depth));
            let at = after_tag(b, rng);
            if rng.random_bool(0.5) {
                splice(b, (at, at), [open, close].concat().as_bytes());
            } else {
                // Wrap what follows up to a later tag end.
                let end = (at..b.len())
                    .filter(|&i| b[i] == b'>')
                    .nth(rng.random_range(0..8));
                let end = end.map_or(b.len(), |i| i + 1);
                let inner = b[at..end].to_vec();
                splice(
                    b,
                    (at, end),
                    &[open.as_bytes(), &inner, close.as_bytes()].concat(),
                );
            }
        }
    }
}

/// One mutant of a random seed: (seed name, bytes, mutations applied).
fn mutant(
    seeds: &[(String, Vec<u8>)],
    fmt: Format,
    base_seed: u64,
    iter: u64,
) -> (String, Vec<u8>, Vec<&'static str>) {
    let mut rng = ChaCha8Rng::seed_from_u64(base_seed ^ iter.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    // Valid seeds more often than bad ones: their mutants reach deeper into the loaders.
    let good: Vec<&(String, Vec<u8>)> = seeds.iter().filter(|s| !s.0.starts_with("bad_")).collect();
    let (name, seed) = if rng.random_bool(0.7) && !good.is_empty() {
        *good.choose(&mut rng).expect("non-empty")
    } else {
        seeds.choose(&mut rng).expect("seeds")
    };
    let mut b = seed.clone();
    let mut ops = Vec::new();
    // Mostly one or two mutations, up to six.
    let count = 1 + (0..5).take_while(|_| rng.random_bool(0.45)).count();
    for _ in 0..count {
        ops.push(mutate_once(&mut b, fmt, seeds, &mut rng));
    }
    (name.clone(), b, ops)
}

// ---------------------------------------------------------------------------------------------
// Checks.

/// What went wrong with one mutant.
struct Failure {
    iter: u64,
    seed: String,
    ops: Vec<&'static str>,
    what: String,
    saved: PathBuf,
}

/// Runs `f`, turning a panic into `Err(message)`.
fn guarded<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
        p.downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "(non-string panic)".into())
    })
}

/// Whether a mutant names only relative paths without `..`, so that loaders which follow its
/// paths stay inside the temporary root.
fn stays_inside(text: &[u8]) -> bool {
    let s = String::from_utf8_lossy(text);
    !s.contains("..")
        && !strings(text).iter().any(|&(a, e)| {
            let v = &text[a..e];
            v.first().is_some_and(|c| b"/\\~".contains(c)) || v.get(1) == Some(&b':')
        })
        && !s.contains("'/")
}

fn all_finite(v: impl IntoIterator<Item = f64>) -> bool {
    v.into_iter().all(f64::is_finite)
}

fn iso_finite(t: &nalgebra::Isometry3<f64>) -> bool {
    all_finite(t.translation.vector.iter().copied())
        && all_finite(t.rotation.coords.iter().copied())
        && (t.rotation.coords.norm() - 1.0).abs() < 1e-9
}

/// Cheap validity of a loaded robot: every number finite, limits ordered, masses and sizes
/// positive, and the kinematics and mass matrix finite at a configuration inside the limits.
fn robot_problems(m: &RobotModel) -> Vec<String> {
    let mut p = Vec::new();
    if m.dof() == 0 || m.links.len() != m.dof() + 1 {
        p.push(format!("{} joints, {} links", m.dof(), m.links.len()));
        return p;
    }
    for j in &m.joints {
        if !iso_finite(&j.parent_from_joint) {
            p.push(format!(
                "joint {}: origin {:?}",
                j.name, j.parent_from_joint
            ));
        }
        if !all_finite(j.axis.iter().copied()) || (j.axis.norm() - 1.0).abs() > 1e-9 {
            p.push(format!("joint {}: axis {:?}", j.name, j.axis));
        }
        if let JointKind::Revolute { lower, upper } = j.kind
            && !(lower.is_finite() && upper.is_finite() && lower < upper)
        {
            p.push(format!("joint {}: limits {lower} {upper}", j.name));
        }
        let limits_ok = [j.effort_limit, j.velocity_limit]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
            && [j.damping, j.friction]
                .iter()
                .all(|v| v.is_finite() && *v >= 0.0);
        if !limits_ok {
            p.push(format!(
                "joint {}: effort/velocity/damping/friction",
                j.name
            ));
        }
    }
    for (i, l) in m.links.iter().enumerate() {
        let ine = &l.inertial;
        let mass_ok = ine.mass.is_finite() && (ine.mass > 0.0 || (i == 0 && ine.mass == 0.0));
        if !mass_ok
            || !all_finite(ine.com.iter().copied())
            || !all_finite(ine.inertia_com.iter().copied())
        {
            p.push(format!("link {}: inertial {ine:?}", l.name));
        }
        for s in &l.collision {
            let ok = match *s {
                CollisionShape::Capsule { a, b, radius } => {
                    all_finite(a.iter().chain(b.iter()).copied()) && radius > 0.0
                }
                CollisionShape::Cuboid {
                    link_from_shape,
                    half_extents,
                } => iso_finite(&link_from_shape) && half_extents.iter().all(|h| *h > 0.0),
                CollisionShape::Cylinder {
                    link_from_shape,
                    half_height,
                    radius,
                } => iso_finite(&link_from_shape) && half_height > 0.0 && radius > 0.0,
                CollisionShape::Ball { center, radius } => {
                    all_finite(center.iter().copied()) && radius > 0.0
                }
            };
            if !ok {
                p.push(format!("link {}: collision {s:?}", l.name));
            }
        }
    }
    if !iso_finite(&m.last_link_from_tool) || !all_finite(m.gravity.iter().copied()) {
        p.push("tool frame or gravity not finite".into());
    }
    if !p.is_empty() {
        return p;
    }
    let q: Vec<f64> = m
        .joints
        .iter()
        .map(|j| match j.kind {
            JointKind::Revolute { lower, upper } => 0.5 * lower + 0.5 * upper,
            JointKind::Continuous => 0.3,
        })
        .collect();
    match m.tool_pose(&q) {
        Ok(t) if iso_finite(&t) => {}
        other => p.push(format!("tool pose at {q:?}: {other:?}")),
    }
    match m.mass_matrix(&q, &m.inertial_parameters()) {
        Ok(h) if all_finite(h.iter().copied()) => {}
        other => p.push(format!("mass matrix at {q:?}: {other:?}")),
    }
    p
}

/// A temporary repository layout: `assets/` copied, the corpus's real scenarios under
/// `scenarios/` (Table 5's `base` resolves there), and the mutant beside them.
struct TempRoot(PathBuf);

impl TempRoot {
    fn new(tag: &str) -> Self {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("fuzz_loaders-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        copy_dir(&repo().join("assets"), &dir.join("assets"));
        std::fs::create_dir_all(dir.join("scenarios")).unwrap();
        for (name, text) in corpus("scenarios", "toml") {
            if !name.starts_with("bad_") {
                std::fs::write(dir.join("scenarios").join(&name), text).unwrap();
            }
        }
        Self(dir)
    }
}

impl Drop for TempRoot {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// Saves a failing mutant where it survives the temporary root.
fn save_failure(tag: &str, iter: u64, ext: &str, bytes: &[u8]) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("fuzz_failures");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{tag}-{}-{iter}.{ext}", env_u64("FUZZ_SEED", 2020)));
    std::fs::write(&p, bytes).unwrap();
    p
}

fn report(
    tag: &str,
    n: u64,
    started: Instant,
    tally: &BTreeMap<String, usize>,
    failures: &[Failure],
) {
    println!(
        "{tag}: {n} mutants in {:.2} s (FUZZ_SEED {}, FUZZ_FROM {})",
        started.elapsed().as_secs_f64(),
        env_u64("FUZZ_SEED", 2020),
        env_u64("FUZZ_FROM", 0)
    );
    for (k, v) in tally {
        println!("  {k}: {v}");
    }
    let shown: Vec<String> = failures
        .iter()
        .take(20)
        .map(|f| {
            format!(
                "iteration {} (seed file {}, mutations {:?}): {}\n  input saved as {}",
                f.iter,
                f.seed,
                f.ops,
                f.what,
                f.saved.display()
            )
        })
        .collect();
    assert!(
        failures.is_empty(),
        "{tag}: {} of {n} mutants failed (replay one with FUZZ_SEED={} FUZZ_FROM=<iteration> FUZZ_ITERS=1):\n{}",
        failures.len(),
        env_u64("FUZZ_SEED", 2020),
        shown.join("\n")
    );
}

// ---------------------------------------------------------------------------------------------
// The fuzz runs.

/// Everything the scenario loaders did wrong with one mutant at `path` (empty: all good).
fn scenario_problems(
    path: &Path,
    root: &Path,
    bytes: &[u8],
    tally: &mut BTreeMap<String, usize>,
) -> Vec<String> {
    let mut problems = Vec::new();
    let shown = path.display().to_string();
    let mut count = |k: &str| *tally.entry(k.to_string()).or_default() += 1;
    let follow = stays_inside(bytes);
    if !follow {
        count("paths not followed (absolute or ..)");
    }

    let loaded = match guarded(|| vs_scenario::load(path, root)) {
        Err(p) => {
            problems.push(format!("vs_scenario::load panicked: {p}"));
            None
        }
        Ok(Err(e)) => {
            count("load: rejected");
            let msg = e.to_string();
            if !msg.contains(&shown) {
                problems.push(format!("load error does not name the file: {msg}"));
            }
            None
        }
        Ok(Ok(l)) => {
            count("load: accepted");
            let s = &l.scenario;
            let finite = [s.duration, s.plant.dt, s.controller.rate_hz]
                .iter()
                .all(|v| v.is_finite() && *v > 0.0)
                && all_finite(s.robot.initial_q.iter().copied())
                && !s.robot.initial_q.is_empty();
            if !finite {
                problems.push(format!("load accepted non-finite or empty values: {s:?}"));
            }
            Some(l)
        }
    };

    if let Ok(text) = std::str::from_utf8(bytes) {
        match guarded(|| vs_scenario::parse(text, path, root)) {
            Err(p) => problems.push(format!("vs_scenario::parse panicked: {p}")),
            Ok(Err(e)) => {
                let msg = e.to_string();
                if !msg.contains(&shown) {
                    problems.push(format!("parse error does not name the file: {msg}"));
                }
                if loaded.is_some() {
                    problems.push(format!("load accepted what parse rejects: {msg}"));
                }
            }
            Ok(Ok(_)) => {}
        }
    }

    match guarded(|| vs_scenario::list(root)) {
        Err(p) => problems.push(format!("vs_scenario::list panicked: {p}")),
        Ok(entries) => match entries.iter().find(|(name, _)| name == "fuzz_mutant") {
            None => problems.push("list does not show the mutant".into()),
            Some((_, Err(e))) if !e.to_string().contains(&shown) => {
                problems.push(format!("list error does not name the file: {e}"))
            }
            _ => {}
        },
    }

    if follow {
        match guarded(|| testbed::study::Table5::load(&shown, root)) {
            Err(p) => problems.push(format!("Table5::load panicked: {p}")),
            Ok(Err(e)) => {
                count("table5: rejected");
                let msg = format!("{e:#}");
                if !msg.contains(&shown) {
                    problems.push(format!("Table5::load error does not name the file: {msg}"));
                }
            }
            Ok(Ok(t)) => {
                count("table5: accepted");
                if t.study.groups.is_empty() || !t.study.duration.is_finite() {
                    problems.push("Table5::load accepted an empty or non-finite study".into());
                }
            }
        }
        if let Some(l) = loaded {
            match guarded(|| runnable(&l)) {
                Err(p) => problems.push(format!("Models::build panicked: {p}")),
                Ok(Err(e)) => {
                    count("build: rejected");
                    let msg = format!("{e:#}");
                    if !msg.contains(&shown) {
                        problems.push(format!("Models::build error does not name the file: {msg}"));
                    }
                }
                Ok(Ok(w)) => {
                    count("build: accepted");
                    let ok = w.model.dof() == l.scenario.robot.initial_q.len()
                        && w.rates.steps_per_control >= 1
                        && all_finite(w.truth.theta_d.iter().copied())
                        && w.truth
                            .theta_k
                            .iter()
                            .all(|t| all_finite(t.iter().copied()))
                        && w.truth
                            .theta_z
                            .iter()
                            .all(|t| all_finite(t.iter().copied()));
                    if !ok {
                        problems.push("Models::build accepted a non-finite world".into());
                    }
                }
            }
        }
    }
    problems
}

#[test]
fn fuzz_scenario_loaders() {
    let seeds = corpus("scenarios", "toml");
    let root = TempRoot::new("scenarios");
    // Relative paths a mutant gives Table 5 as its `base` resolve against the working directory:
    // make that the temporary root. No other test of this file depends on it.
    std::env::set_current_dir(&root.0).unwrap();
    let path = root.0.join("scenarios/fuzz_mutant.toml");
    let (base, from, n) = (
        env_u64("FUZZ_SEED", 2020),
        env_u64("FUZZ_FROM", 0),
        env_u64("FUZZ_ITERS", 2000),
    );
    let started = Instant::now();
    let mut tally = BTreeMap::new();
    let mut failures = Vec::new();
    for iter in from..from + n {
        let (seed, bytes, ops) = mutant(&seeds, Format::Toml, base, iter);
        std::fs::write(&path, &bytes).unwrap();
        let problems = scenario_problems(&path, &root.0, &bytes, &mut tally);
        if !problems.is_empty() {
            let saved = save_failure("scenario", iter, "toml", &bytes);
            failures.push(Failure {
                iter,
                seed,
                ops,
                what: problems.join("; "),
                saved,
            });
        }
    }
    std::env::set_current_dir(repo()).unwrap();
    report("scenario loaders", n, started, &tally, &failures);
}

#[test]
fn fuzz_urdf_loaders() {
    let seeds = corpus("urdf", "urdf");
    let root = TempRoot::new("urdf");
    let path = root.0.join("fuzz_mutant.urdf");
    let shown = path.display().to_string();
    let label = "fuzz-label-for-string.urdf";
    let (base, from, n) = (
        env_u64("FUZZ_SEED", 2020),
        env_u64("FUZZ_FROM", 0),
        env_u64("FUZZ_ITERS", 2000),
    );
    let started = Instant::now();
    let mut tally: BTreeMap<String, usize> = BTreeMap::new();
    let mut failures = Vec::new();
    for iter in from..from + n {
        let (seed, bytes, ops) = mutant(&seeds, Format::Xml, base, iter);
        std::fs::write(&path, &bytes).unwrap();
        let mut problems = Vec::new();
        let from_file = match guarded(|| RobotModel::from_urdf_file(&path)) {
            Err(p) => {
                problems.push(format!("from_urdf_file panicked: {p}"));
                None
            }
            Ok(Err(e)) => {
                *tally.entry("file: rejected".into()).or_default() += 1;
                if !e.to_string().contains(&shown) {
                    problems.push(format!("from_urdf_file error does not name the file: {e}"));
                }
                Some(false)
            }
            Ok(Ok(m)) => {
                *tally.entry("file: accepted".into()).or_default() += 1;
                problems.extend(robot_problems(&m));
                Some(true)
            }
        };
        if let Ok(text) = std::str::from_utf8(&bytes) {
            match guarded(|| RobotModel::from_urdf_str(text, label)) {
                Err(p) => problems.push(format!("from_urdf_str panicked: {p}")),
                Ok(Err(e)) => {
                    if !e.to_string().contains(label) {
                        problems.push(format!("from_urdf_str error does not name its source: {e}"));
                    }
                    if from_file == Some(true) {
                        problems.push(format!("the file loads but the same text does not: {e}"));
                    }
                }
                Ok(Ok(_)) => {
                    if from_file == Some(false) {
                        problems.push("the text loads but the same file does not".into());
                    }
                }
            }
        } else {
            *tally.entry("not UTF-8".into()).or_default() += 1;
        }
        if !problems.is_empty() {
            let saved = save_failure("urdf", iter, "urdf", &bytes);
            failures.push(Failure {
                iter,
                seed,
                ops,
                what: problems.join("; "),
                saved,
            });
        }
    }
    report("URDF loaders", n, started, &tally, &failures);
}

/// The corpus is what the fuzzing needs: every `bad_*` seed is rejected (by the loader or the
/// world builder) with an error naming it, every other seed loads (so mutants reach validation and the world builder, not only the
/// parser). When the scenario format changes, refresh the seeds from `scenarios/`.
#[test]
fn corpus_seeds_behave_as_expected() {
    let root = repo();
    let dir = root.join("tests/fuzz_corpus/scenarios");
    for (name, _) in corpus("scenarios", "toml") {
        let path = dir.join(&name);
        let result = vs_scenario::load(&path, &root);
        match (name.starts_with("bad_"), result) {
            // Some bad seeds parse and validate but cannot be built (tests/bad_scenarios/).
            (true, Ok(l)) => match runnable(&l) {
                Ok(_) => panic!("{name}: a bad seed loads and builds"),
                Err(e) => assert!(
                    format!("{e:#}").contains(&path.display().to_string()),
                    "{e:#}"
                ),
            },
            (true, Err(e)) => {
                let msg = e.to_string();
                assert!(msg.contains(&path.display().to_string()), "{msg}");
                // The inputs the fuzzer found (finite numbers too large to compute with).
                assert!(
                    !name.contains("huge") || msg.contains("out of range"),
                    "{msg}"
                );
            }
            (false, Err(e)) if name == "table5.toml" => {
                // A study: vs_scenario::load refuses it; the study loader takes it.
                assert!(e.to_string().contains("study"), "{e}");
                testbed::study::Table5::load(&path.display().to_string(), &root)
                    .unwrap_or_else(|e| panic!("{name}: {e:#} (refresh the seed from scenarios/)"));
            }
            (false, Err(e)) => panic!("{name}: {e} (refresh the seed from scenarios/)"),
            (false, Ok(l)) => {
                runnable(&l).unwrap_or_else(|e| panic!("{name}: {e:#}"));
            }
        }
    }
    let dir = root.join("tests/fuzz_corpus/urdf");
    for (name, _) in corpus("urdf", "urdf") {
        let path = dir.join(&name);
        match (name.starts_with("bad_"), RobotModel::from_urdf_file(&path)) {
            (true, Ok(_)) => panic!("{name}: a bad seed loads"),
            (true, Err(e)) => {
                let msg = e.to_string();
                assert!(msg.contains(&path.display().to_string()), "{msg}");
                assert!(
                    !name.contains("huge") || msg.contains("out of range"),
                    "{msg}"
                );
                assert!(!name.contains("deep") || msg.contains("nested"), "{msg}");
            }
            (false, Err(e)) => panic!("{name}: {e}"),
            (false, Ok(m)) => assert!(
                robot_problems(&m).is_empty(),
                "{name}: {:?}",
                robot_problems(&m)
            ),
        }
    }
}

/// The mutator is deterministic (a failure replays from its numbers) and does mutate.
#[test]
fn mutants_are_deterministic_and_differ_from_their_seeds() {
    for (dir, ext, fmt) in [
        ("scenarios", "toml", Format::Toml),
        ("urdf", "urdf", Format::Xml),
    ] {
        let seeds = corpus(dir, ext);
        let mut changed = 0;
        for iter in 0..200 {
            let a = mutant(&seeds, fmt, 7, iter);
            let b = mutant(&seeds, fmt, 7, iter);
            assert_eq!(a.1, b.1, "{dir} iteration {iter} is not reproducible");
            let seed = &seeds.iter().find(|s| s.0 == a.0).unwrap().1;
            changed += usize::from(&a.1 != seed);
        }
        // A mutation can be a no-op (a line swapped with an identical one), but rarely.
        assert!(
            changed > 180,
            "{dir}: only {changed} of 200 mutants differ from their seed"
        );
    }
}
