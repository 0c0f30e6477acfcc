//! CSV trace writer: bit-exact round trip, empty cells, `.partial` life cycle.

use std::path::PathBuf;

use vs_recorder::{RecorderError, TraceWriter};

fn unique_dir(name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir =
        std::env::temp_dir().join(format!("vs_recorder_{name}_{}_{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn partial(path: &std::path::Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// Values chosen to break naive formatting: many digits, subnormals, extremes, signed zero.
fn tricky_values() -> Vec<f64> {
    vec![
        0.1,
        1.0 / 3.0,
        -2.0 / 7.0,
        0.123_456_789_012_345_67,
        -0.0,
        0.0,
        f64::MIN_POSITIVE,
        5e-324,
        1e-300,
        1e300,
        f64::MAX,
        -f64::MAX,
        f64::EPSILON,
        123_456_789.123_456_78,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ]
}

#[test]
fn round_trip_is_bit_exact_with_empty_cells() {
    let dir = unique_dir("trace");
    let path = dir.join("trace.csv");
    let columns = vec!["t".to_owned(), "x".to_owned(), "y".to_owned()];
    let mut w = TraceWriter::create(&path, columns.clone()).unwrap();
    assert_eq!(w.num_columns(), 3);
    assert_eq!(w.path(), path.as_path());

    let values = tricky_values();
    let mut rows: Vec<[Option<f64>; 3]> = Vec::new();
    for (i, &v) in values.iter().enumerate() {
        // Mix in `None` at every position.
        let none_at = i % 4;
        let mut row = [Some(i as f64 * 1e-3), Some(v), Some(-v)];
        if none_at < 3 {
            row[none_at] = None;
        }
        rows.push(row);
    }
    rows.push([None, None, None]);
    for row in &rows {
        w.write_row(row).unwrap();
    }
    assert_eq!(w.num_rows(), rows.len() as u64);

    // Before `finish`: only the `.partial` file exists, and after a flush it holds every row.
    w.flush().unwrap();
    assert!(partial(&path).exists());
    assert!(!path.exists());
    let text_partial = std::fs::read_to_string(partial(&path)).unwrap();
    assert_eq!(text_partial.lines().count(), rows.len() + 1);

    let final_path = w.finish(true).unwrap();
    assert_eq!(final_path, path);
    assert!(path.exists());
    assert!(!partial(&path).exists());

    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text, text_partial, "finish must not change the content");
    assert!(text.ends_with('\n'));
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), "t,x,y");
    for (line, row) in lines.zip(&rows) {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), 3, "{line}");
        for (cell, want) in cells.iter().zip(row) {
            match want {
                None => assert_eq!(*cell, "", "None must be an empty cell"),
                Some(want) => {
                    let got: f64 = cell.parse().unwrap_or_else(|e| panic!("{cell:?}: {e}"));
                    if want.is_nan() {
                        assert!(got.is_nan(), "{cell}");
                    } else {
                        assert_eq!(got.to_bits(), want.to_bits(), "{cell} vs {want:e}");
                    }
                }
            }
        }
    }
    // Full precision where needed (shortest round trip keeps all 17 significant digits here).
    assert!(text.contains("0.12345678901234566"), "{text}");
    assert!(text.contains("0.3333333333333333"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn stopped_run_keeps_its_rows_in_partial() {
    let dir = unique_dir("trace_stopped");
    let path = dir.join("trace.csv");
    let mut w = TraceWriter::create(&path, vec!["a".into(), "b".into()]).unwrap();
    for i in 0..1000 {
        w.write_row(&[Some(i as f64), None]).unwrap();
    }
    drop(w); // No `finish`: as if the run loop stopped early.
    assert!(!path.exists());
    let text = std::fs::read_to_string(partial(&path)).unwrap();
    assert_eq!(text.lines().count(), 1001);
    assert!(text.ends_with("999,\n"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn incomplete_run_still_gets_the_final_name() {
    let dir = unique_dir("trace_incomplete");
    let path = dir.join("trace.csv");
    let mut w = TraceWriter::create(&path, vec!["a".into()]).unwrap();
    w.write_row(&[Some(1.5)]).unwrap();
    w.finish(false).unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "a\n1.5\n");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_rows_and_column_names_are_errors() {
    let dir = unique_dir("trace_errors");
    let path = dir.join("trace.csv");
    let err = TraceWriter::create(&path, vec!["a,b".into()]).unwrap_err();
    assert!(matches!(err, RecorderError::BadColumnName { .. }), "{err}");
    assert!(!partial(&path).exists());

    let mut w = TraceWriter::create(&path, vec!["a".into(), "b".into()]).unwrap();
    let err = w.write_row(&[Some(1.0)]).unwrap_err();
    assert!(
        matches!(
            err,
            RecorderError::RowLength {
                row: 0,
                expected: 2,
                got: 1,
                ..
            }
        ),
        "{err}"
    );
    assert_eq!(w.num_rows(), 0);
    w.finish(true).unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "a,b\n");
    std::fs::remove_dir_all(&dir).unwrap();
}
