//! Locating the field a TOML parse error is about.

use crate::ScenarioError;

/// A TOML error as a [`ScenarioError::Parse`], prefixed with the dotted field it is about where
/// that can be told from the text. The parser's own message (key, line, column, snippet) names
/// the key of a wrong value, but inside an internally tagged table (`[controller.scheme]`,
/// `[controller.scheme.gain]`) serde buffers the table first and the parser can then only point
/// at the table's header, with a message such as `invalid type: string "3e-4", expected f64`.
pub(crate) fn parse_error(
    text: &str,
    file: &std::path::Path,
    e: &toml::de::Error,
) -> ScenarioError {
    let message = e.to_string();
    let field = e
        .span()
        .and_then(|span| locate_parse_error(text, span.start, e.message()));
    ScenarioError::Parse {
        file: file.to_path_buf(),
        reason: match field {
            Some(f) => format!("field `{f}`: {message}"),
            None => message,
        },
    }
}

/// The dotted path of the field a parse error at byte `at` is about, if it can be found.
fn locate_parse_error(text: &str, at: usize, message: &str) -> Option<String> {
    let at = at.min(text.len());
    let line_start = text.get(..at)?.rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next().unwrap_or("").trim();
    let header =
        table_header(line).map(|(path, array)| resolve_header(text, line_start, path, array));
    let missing = backticked(message, "missing field `");
    if let Some(key) = missing {
        return match header {
            // A missing field is reported at the header of its table; when the table has
            // sub-tables it may be one of theirs (tagged tables are buffered whole), so say nothing.
            Some(path) => {
                let table = lookup(text, &path)?;
                (!table.values().any(|v| v.is_table())).then(|| join(&path, key))
            }
            None if at == 0 => Some(key.to_owned()),
            None => key_line(text, line_start, line).map(|k| format!("{k}.{key}")),
        };
    }
    match header {
        Some(path) => {
            let table = lookup(text, &path)?;
            let rel = find_in_table(&table, message)?;
            Some(join(&path, &rel))
        }
        None => key_line(text, line_start, line),
    }
}

/// `[a.b]` → (["a", "b"], false), `[[obstacles]]` → (["obstacles"], true).
fn table_header(line: &str) -> Option<(Vec<String>, bool)> {
    let line = line.split('#').next().unwrap_or("").trim();
    let (inner, array) = if let Some(s) = line.strip_prefix("[[") {
        (s.strip_suffix("]]")?, true)
    } else {
        (line.strip_prefix('[')?.strip_suffix(']')?, false)
    };
    let ok = |c: char| c.is_ascii_alphanumeric() || "_-. \"'".contains(c);
    if inner.trim().is_empty() || !inner.chars().all(ok) {
        return None;
    }
    let parts = inner
        .split('.')
        .map(|p| p.trim().trim_matches(|c| c == '"' || c == '\'').to_owned())
        .collect();
    Some((parts, array))
}

/// A header's dotted path, with the index of an array-of-tables entry (`obstacles[1]`).
fn resolve_header(text: &str, line_start: usize, path: Vec<String>, array: bool) -> String {
    let mut s = path.join(".");
    if array {
        let index = text[..line_start]
            .lines()
            .filter(|l| table_header(l.trim()) == Some((path.clone(), true)))
            .count();
        s = format!("{s}[{index}]");
    }
    s
}

/// For a `key = value` line, the key's dotted path under the nearest table header above it.
fn key_line(text: &str, line_start: usize, line: &str) -> Option<String> {
    if line.starts_with('#') {
        return None;
    }
    let (key, _) = line.split_once('=')?;
    let key = key.trim().trim_matches(|c| c == '"' || c == '\'');
    let bare = |c: char| c.is_ascii_alphanumeric() || "_-.".contains(c);
    if key.is_empty() || !key.chars().all(bare) {
        return None;
    }
    // The starts of the lines above (each just after a `\n`, so char boundaries), searched
    // nearest first.
    let starts = std::iter::once(0)
        .chain(text[..line_start].match_indices('\n').map(|(i, _)| i + 1))
        .filter(|&s| s < line_start)
        .collect::<Vec<_>>();
    for &start in starts.iter().rev() {
        let l = text[start..].lines().next().unwrap_or("");
        if let Some((path, array)) = table_header(l.trim()) {
            let table = resolve_header(text, start, path, array);
            return Some(join(&table, key));
        }
    }
    Some(key.to_owned())
}

fn join(table: &str, key: &str) -> String {
    if table.is_empty() {
        key.to_owned()
    } else {
        format!("{table}.{key}")
    }
}

/// The untyped table at a dotted header path (arrays of tables by their `[i]`).
fn lookup(text: &str, path: &str) -> Option<toml::Table> {
    let doc: toml::Table = toml::from_str(text).ok()?;
    let mut t = doc;
    for seg in path.split('.') {
        let (name, index) = match seg.strip_suffix(']').and_then(|s| s.split_once('[')) {
            Some((n, i)) => (n, Some(i.parse::<usize>().ok()?)),
            None => (seg, None),
        };
        let v = t.remove(name)?;
        t = match (v, index) {
            (toml::Value::Table(t), None) => t,
            (toml::Value::Array(mut a), Some(i)) if i < a.len() => match a.swap_remove(i) {
                toml::Value::Table(t) => t,
                _ => return None,
            },
            _ => return None,
        };
    }
    Some(t)
}

/// The text between `prefix` and the next backtick of `message`.
fn backticked<'m>(message: &'m str, prefix: &str) -> Option<&'m str> {
    let rest = &message[message.find(prefix)? + prefix.len()..];
    Some(&rest[..rest.find('`')?])
}

/// Inside a table reported as a whole, the one key (dotted, relative) the serde message is about:
/// the unknown field, or the one value of the unexpected type and value.
pub(crate) fn find_in_table(table: &toml::Table, message: &str) -> Option<String> {
    let mut hits = Vec::new();
    if let Some(key) = backticked(message, "unknown field `") {
        walk(table, "", &mut |path, k, _| {
            if k == key {
                hits.push(path.to_owned());
            }
        });
    } else if let Some(variant) = backticked(message, "unknown variant `") {
        walk(table, "", &mut |path, _, v| {
            if v.as_str() == Some(variant) {
                hits.push(path.to_owned());
            }
        });
    } else {
        let unexpected = message
            .strip_prefix("invalid type: ")
            .or_else(|| message.strip_prefix("invalid value: "))?;
        let unexpected = unexpected.split(", expected").next()?;
        let number = |prefix: &str| {
            unexpected
                .strip_prefix(prefix)
                .and_then(|s| s.strip_prefix('`')?.strip_suffix('`'))
                .map(str::to_owned)
        };
        walk(table, "", &mut |path, _, v| {
            let matches = match v {
                toml::Value::String(s) => unexpected == format!("string {s:?}"),
                toml::Value::Float(f) => number("floating point ")
                    .and_then(|x| x.parse::<f64>().ok())
                    .is_some_and(|x| x == *f || (x.is_nan() && f.is_nan())),
                toml::Value::Integer(i) => number("integer ").is_some_and(|x| x == i.to_string()),
                toml::Value::Boolean(b) => number("boolean ").is_some_and(|x| x == b.to_string()),
                toml::Value::Array(_) => unexpected == "sequence",
                toml::Value::Table(_) => unexpected == "map",
                toml::Value::Datetime(_) => false,
            };
            if matches {
                hits.push(path.to_owned());
            }
        });
    }
    match hits.as_slice() {
        [one] => Some(one.clone()),
        _ => None,
    }
}

/// Calls `f(dotted path, key, value)` for every key of `table` and of its sub-tables.
fn walk(table: &toml::Table, prefix: &str, f: &mut dyn FnMut(&str, &str, &toml::Value)) {
    for (k, v) in table {
        let path = join(prefix, k);
        f(&path, k, v);
        if let toml::Value::Table(t) = v {
            walk(t, &path, f);
        }
    }
}
