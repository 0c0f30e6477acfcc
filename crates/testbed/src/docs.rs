//! The references generated from the code, so that they cannot drift from it:
//!
//! - the JSON Schemas of the file formats (`schema/*.schema.json`), from the serde types the
//!   loaders deserialize (schemars), with `[controller.scheme]` described by each shipped
//!   scheme's own typed configuration ([`ControllerRegistry::shipped_schemas`]);
//! - the file formats' reference (`docs/reference/scenario.md`), from those schemas;
//! - the command line's reference (`docs/reference/cli.md`), from the clap definitions.
//!
//! `crates/testbed/tests/generated_docs.rs` compares each with the file in the repository and
//! fails when one is stale; `UPDATE_GENERATED=1 cargo test -p testbed --test generated_docs`
//! rewrites them.

use schemars::generate::SchemaSettings;
use serde_json::{Map, Value, json};

use crate::benchmark::{ContenderFile, SuiteFile};
use crate::controllers::ControllerRegistry;
use vs_scenario::{DiscretizationStudy, Scenario, Table5Study};

/// A generated file: its path relative to the repository root and its text.
pub struct Generated {
    /// Path from the repository root.
    pub path: &'static str,
    /// The whole text.
    pub text: String,
}

/// Every generated file.
pub fn generated() -> Vec<Generated> {
    let schemas = schemas();
    let mut out: Vec<Generated> = schemas
        .iter()
        .map(|(path, _, schema)| Generated {
            path,
            text: format!("{}\n", serde_json::to_string_pretty(schema).unwrap()),
        })
        .collect();
    out.push(Generated {
        path: "docs/reference/scenario.md",
        text: formats_markdown(&schemas),
    });
    out.push(Generated {
        path: "docs/reference/cli.md",
        text: cli_markdown(&mut crate::cli::command()),
    });
    out
}

/// The kind of file each schema describes: (schema path, title, schema).
type Schemas = Vec<(&'static str, &'static str, Value)>;

/// The schema of `T` (draft-07, which taplo and every editor's TOML language server read), with
/// `[controller.scheme]` replaced by the shipped schemes' own schemas.
fn schema_of<T: schemars::JsonSchema>(title: &str) -> Value {
    let mut generator = SchemaSettings::draft07().into_generator();
    let schemes = ControllerRegistry::shipped_schemas(&mut generator);
    // The typed configuration the `ibuvs` file form is parsed into: its field docs describe
    // the file's keys of the same name that have none of their own.
    let config = serde_json::to_value(schemars::schema_for!(vs_control::IbuvsConfig)).unwrap();
    let root = generator.root_schema_for::<T>();
    let mut v = serde_json::to_value(root).unwrap();
    v["title"] = json!(title);
    let defs = v
        .as_object_mut()
        .unwrap()
        .entry("definitions")
        .or_insert_with(|| json!({}))
        .as_object_mut()
        .unwrap();
    for (name, def) in generator.take_definitions(true) {
        defs.entry(name).or_insert(def);
    }
    if defs.contains_key("SchemeSpec") {
        let mut cases = Vec::new();
        let mut kinds = Vec::new();
        for (kind, schema) in &schemes {
            let schema = serde_json::to_value(schema).unwrap();
            // The scheme's keys less `kind`: add it to the definition the reference names.
            if let Some(name) = schema["$ref"]
                .as_str()
                .and_then(|r| r.strip_prefix("#/definitions/"))
                && let Some(def) = defs.get_mut(name)
            {
                if *kind == "ibuvs"
                    && let Some(props) = def["properties"].as_object_mut()
                {
                    for (k, p) in props.iter_mut() {
                        let from = &config["properties"][k]["description"];
                        if p.get("description").is_none() && from.is_string() {
                            p["description"] = from.clone();
                        }
                    }
                }
                def["properties"]
                    .as_object_mut()
                    .unwrap()
                    .insert("kind".into(), json!({ "const": kind }));
                if let Some(req) = def["required"].as_array_mut() {
                    req.insert(0, json!("kind"));
                }
            }
            cases.push(json!({
                "if": { "properties": { "kind": { "const": kind } }, "required": ["kind"] },
                "then": schema,
            }));
            kinds.push(json!(kind));
        }
        defs.insert(
            "SchemeSpec".into(),
            json!({
                "description": "`[controller.scheme]`: the scheme's `kind` and its own keys, \
                    parsed by that kind's registered parser. The shipped kinds' keys are checked \
                    here; a kind registered by another program (`ControllerRegistry::register`) \
                    is checked by its own parser only.",
                "type": "object",
                "properties": { "kind": {
                    "description": "Which scheme: a shipped one or one registered elsewhere.",
                    "type": "string",
                    "examples": kinds,
                } },
                "required": ["kind"],
                "allOf": cases,
            }),
        );
    }
    drop_null_defaults(&mut v);
    sort_keys(&mut v);
    v
}

/// `"default": null` (an absent `Option`): TOML has no null, and an editor would offer it.
fn drop_null_defaults(v: &mut Value) {
    match v {
        Value::Object(m) => {
            if m.get("default") == Some(&Value::Null) {
                m.remove("default");
            }
            m.values_mut().for_each(drop_null_defaults);
        }
        Value::Array(a) => a.iter_mut().for_each(drop_null_defaults),
        _ => {}
    }
}

/// The same schema with no key required (an `extends` file gives only what it changes), and
/// the `extends` key.
fn overlay(mut schema: Value, title: &str) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(m) => {
                m.remove("required");
                for (k, x) in m.iter_mut() {
                    // An `if` keeps its `required`: it selects a case by a key present.
                    if k != "if" {
                        strip(x);
                    }
                }
            }
            Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut schema);
    schema["title"] = json!(title);
    schema["properties"]["extends"] = json!({
        "description": "The file this one starts from, relative to this file: its tables are \
            taken and this file's keys overlaid (tables merged key by key, other values replaced).",
        "type": "string",
    });
    schema["required"] = json!(["extends"]);
    sort_keys(&mut schema);
    schema
}

/// Objects' keys in order, so that the files do not depend on a map's order.
fn sort_keys(v: &mut Value) {
    match v {
        Value::Object(m) => {
            let mut entries: Vec<(String, Value)> = std::mem::take(m).into_iter().collect();
            entries.sort_by(|a, b| a.0.cmp(&b.0));
            for (k, mut x) in entries {
                sort_keys(&mut x);
                m.insert(k, x);
            }
        }
        Value::Array(a) => a.iter_mut().for_each(sort_keys),
        _ => {}
    }
}

/// The schema files: scenario, scenario overlay, study, study overlay, suite, controller.
pub fn schemas() -> Schemas {
    let scenario = schema_of::<Scenario>("IBUVS testbed scenario (scenarios/*.toml)");
    let study = schema_of::<Table5Study>("IBUVS testbed Table 5 study (study = \"table5\")");
    vec![
        (
            "schema/scenario.schema.json",
            "Scenario files",
            scenario.clone(),
        ),
        (
            "schema/scenario-overlay.schema.json",
            "Scenario files that extend another",
            overlay(
                scenario,
                "IBUVS testbed scenario that extends another (extends = \"…\")",
            ),
        ),
        ("schema/study.schema.json", "Study files", study.clone()),
        (
            "schema/study-overlay.schema.json",
            "Study files that extend another",
            overlay(
                study,
                "IBUVS testbed Table 5 study that extends another (extends = \"…\")",
            ),
        ),
        (
            "schema/discretization-study.schema.json",
            "Discretization study files",
            schema_of::<DiscretizationStudy>(
                "IBUVS testbed discretization study (study = \"discretization\")",
            ),
        ),
        (
            "schema/suite.schema.json",
            "Benchmark suite files",
            schema_of::<SuiteFile>("IBUVS testbed benchmark suite (benchmarks/NAME.toml)"),
        ),
        (
            "schema/controller.schema.json",
            "Benchmark controller files",
            schema_of::<ContenderFile>(
                "IBUVS testbed benchmark controller (benchmarks/controllers/NAME.toml)",
            ),
        ),
    ]
}

/// One paragraph of a description, for a table cell: rustdoc's intra-doc links (`` [`X`] ``)
/// as plain code, and the project's internal tracker references ("(issue 20)") left out.
fn cell(s: &str) -> String {
    let mut t = s
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .replace("[`", "`")
        .replace("`]", "`")
        .replace('|', "\\|");
    for n in 1..100 {
        t = t
            .replace(&format!(" (issue {n})"), "")
            .replace(&format!(", issue {n})"), ")")
            .replace(&format!(" (issue {n}: "), " (");
    }
    t
}

/// The definition a `$ref` names (directly, or as draft-07's `allOf: [{"$ref": …}]`, which
/// keeps a description beside the reference).
fn def_name(v: &Value) -> Option<&str> {
    if let Some(r) = v.get("$ref") {
        return r.as_str()?.strip_prefix("#/definitions/");
    }
    match v.get("allOf")?.as_array()?.as_slice() {
        [one] => def_name(one),
        _ => None,
    }
}

/// Whether a definition is a table of its own (an object, a choice of objects, a scheme section
/// with cases), rather than a value (a number, a string of a few words).
fn is_table(d: &Value) -> bool {
    d.get("properties").is_some()
        || d.get("oneOf")
            .and_then(Value::as_array)
            .is_some_and(|a| a.iter().any(|x| x.get("properties").is_some()))
        || d.get("allOf")
            .and_then(Value::as_array)
            .is_some_and(|a| a.iter().any(|x| x.get("if").is_some()))
}

/// A short type of a schema, for a table cell.
fn type_of(v: &Value, defs: &Map<String, Value>) -> String {
    if let Some(name) = def_name(v) {
        let d = &defs[name];
        if is_table(d) {
            return "table".into();
        }
        return type_of(d, defs);
    }
    if let Some(c) = v.get("const") {
        return format!("`{c}`");
    }
    if let Some(e) = v.get("enum").and_then(Value::as_array) {
        return e
            .iter()
            .map(|x| format!("`{x}`"))
            .collect::<Vec<_>>()
            .join(" or ");
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(a) = v.get(key).and_then(Value::as_array) {
            let mut parts: Vec<String> = Vec::new();
            for x in a.iter().filter(|x| x.get("type") != Some(&json!("null"))) {
                let t = type_of(x, defs);
                if !parts.contains(&t) {
                    parts.push(t);
                }
            }
            return parts.join(" or ");
        }
    }
    let ty: Vec<&str> = match v.get("type") {
        Some(Value::String(s)) => vec![s.as_str()],
        Some(Value::Array(a)) => a.iter().filter_map(Value::as_str).collect(),
        _ => vec![],
    };
    let ty: Vec<&str> = ty.into_iter().filter(|t| *t != "null").collect();
    match ty.as_slice() {
        ["array"] => {
            let item = v.get("items").map_or("value".into(), |i| type_of(i, defs));
            match (v.get("minItems"), v.get("maxItems")) {
                (Some(a), Some(b)) if a == b => format!("[{item}; {a}]"),
                _ => format!("array of {item}"),
            }
        }
        ["integer"] => match v.get("minimum") {
            Some(m) if m == &json!(0) => "integer ≥ 0".into(),
            _ => "integer".into(),
        },
        ["object"] => "table".into(),
        [t] => (*t).into(),
        [] => "any".into(),
        many => many.join(" or "),
    }
}

/// Renders the keys of the object schema `obj` under the heading `path`, then each key that is
/// a table of its own (a definition), depth first.
fn render_object(
    out: &mut String,
    path: &str,
    obj: &Value,
    defs: &Map<String, Value>,
    depth: usize,
) {
    let heading = "#".repeat((depth + 3).min(5));
    if path.is_empty() {
        out.push_str(&format!("\n{heading} Top level\n\n"));
    } else {
        out.push_str(&format!("\n{heading} `{path}`\n\n"));
    }
    if let Some(d) = obj.get("description").and_then(Value::as_str) {
        out.push_str(&format!("{}\n\n", cell(d)));
    }
    let Some(props) = obj.get("properties").and_then(Value::as_object) else {
        return;
    };
    let required: Vec<&str> = obj
        .get("required")
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    out.push_str("| key | type | required / default | meaning |\n|---|---|---|---|\n");
    let mut nested = Vec::new();
    for (k, v) in props {
        let meaning = v
            .get("description")
            .and_then(Value::as_str)
            .or_else(|| def_name(v).and_then(|n| defs[n].get("description")?.as_str()))
            .unwrap_or("");
        let default = if required.contains(&k.as_str()) {
            "required".to_owned()
        } else {
            match v.get("default") {
                Some(Value::Null) | None => "optional".to_owned(),
                Some(Value::Object(_)) => "optional (defaults in its table)".to_owned(),
                Some(d) => format!("`{}`", serde_json::to_string(d).unwrap()),
            }
        };
        out.push_str(&format!(
            "| `{k}` | {} | {default} | {} |\n",
            type_of(v, defs),
            cell(meaning)
        ));
        // A table of its own: a definition with properties, directly or as an array's items.
        let target = def_name(v)
            .map(|n| (n, false))
            .or_else(|| v.get("items").and_then(def_name).map(|n| (n, true)))
            .or_else(|| {
                v.get("anyOf")?
                    .as_array()?
                    .iter()
                    .find_map(def_name)
                    .map(|n| (n, false))
            });
        if let Some((name, array)) = target
            && is_table(&defs[name])
        {
            let sub = if array {
                format!("{path}.{k}[]")
            } else {
                format!("{path}.{k}")
            };
            nested.push((sub.trim_start_matches('.').to_owned(), name.to_owned()));
        }
    }
    for (sub, name) in nested {
        render_def(out, &sub, &defs[&name], defs, depth + 1);
    }
}

/// A definition: an object, a choice of objects (`oneOf`, a tagged enum), or a scheme section
/// whose cases are selected by `kind` (`allOf` of `if`/`then`).
fn render_def(out: &mut String, path: &str, d: &Value, defs: &Map<String, Value>, depth: usize) {
    if let Some(cases) = d.get("allOf").and_then(Value::as_array) {
        render_object(out, path, d, defs, depth);
        for c in cases {
            let kind = &c["if"]["properties"]["kind"]["const"];
            let then = &c["then"];
            let target = def_name(then).map_or(then, |n| &defs[n]);
            render_object(
                out,
                &format!("{path} (kind = {kind})"),
                target,
                defs,
                depth + 1,
            );
        }
    } else if let Some(variants) = d.get("oneOf").and_then(Value::as_array) {
        let heading = "#".repeat((depth + 3).min(5));
        out.push_str(&format!("\n{heading} `{path}`\n\n"));
        if let Some(desc) = d.get("description").and_then(Value::as_str) {
            out.push_str(&format!("{}\n\n", cell(desc)));
        }
        out.push_str("One of:\n\n");
        let mut tables = Vec::new();
        for v in variants {
            let desc = v.get("description").and_then(Value::as_str).unwrap_or("");
            if let Some(tag) = v["properties"]["kind"].get("const") {
                out.push_str(&format!("- `kind = {tag}`: {}\n", cell(desc)));
                tables.push((format!("{path} (kind = {tag})"), v));
            } else {
                out.push_str(&format!("- {}: {}\n", type_of(v, defs), cell(desc)));
                if v.get("properties").is_some() {
                    tables.push((path.to_owned(), v));
                }
            }
        }
        for (p, v) in tables {
            render_object(out, &p, v, defs, depth + 1);
        }
    } else {
        render_object(out, path, d, defs, depth);
    }
}

/// `docs/reference/scenario.md`: every key of every file format, from the schemas.
fn formats_markdown(schemas: &Schemas) -> String {
    let mut out = String::from(
        "# File formats\n\n\
         <!-- Generated by `UPDATE_GENERATED=1 cargo test -p testbed --test generated_docs` from \
         the serde types the loaders deserialize (crates/testbed/src/docs.rs); do not edit. -->\n\n\
         Every key of the scenario, study, benchmark suite and benchmark controller files, with \
         its type, whether it is required or its default, and its meaning, generated from the \
         types the loaders deserialize (their doc comments), through the JSON Schemas in \
         `schema/`. Each shipped file names its schema on its first line (`#:schema \
         ../schema/scenario.schema.json`), so editors with a TOML language server (taplo, \
         \"Even Better TOML\") complete keys and flag unknown ones as you type. The loaders also \
         check what a schema cannot (ranges across fields, the assets, the number of joints and \
         features); their errors name the file and the field.\n\n\
         | file | schema |\n|---|---|\n",
    );
    for (path, title, _) in schemas {
        out.push_str(&format!("| {title} | `{path}` |\n"));
    }
    for (path, title, schema) in schemas {
        if path.contains("overlay") {
            continue;
        }
        let defs = schema["definitions"]
            .as_object()
            .cloned()
            .unwrap_or_default();
        out.push_str(&format!("\n## {title}\n\n`{path}`.\n"));
        render_object(&mut out, "", schema, &defs, 0);
    }
    out
}

/// `docs/reference/cli.md`: every command, argument, default and help text of the command line.
pub fn cli_markdown(cmd: &mut clap::Command) -> String {
    cmd.build();
    let mut out = String::from(
        "# Command line\n\n\
         <!-- Generated by `UPDATE_GENERATED=1 cargo test -p testbed --test generated_docs` from \
         the clap definitions (crates/testbed/src/cli.rs); do not edit. -->\n\n\
         `testbed` is `cargo run --bin testbed --` from the repository root (or \
         `target/debug/testbed` once built). Every command and option, as `--help` prints \
         them.\n",
    );
    render_command(&mut out, cmd, "testbed");
    out
}

fn render_command(out: &mut String, cmd: &mut clap::Command, name: &str) {
    out.push_str(&format!("\n## `{name}`\n\n"));
    if let Some(about) = cmd.get_long_about().or(cmd.get_about()) {
        out.push_str(&format!("{about}\n\n"));
    }
    let usage = cmd.render_usage().to_string();
    let usage = usage.trim_start_matches("Usage: ");
    out.push_str(&format!("```text\n{usage}\n```\n\n"));
    let args: Vec<&clap::Arg> = cmd
        .get_arguments()
        .filter(|a| !a.is_hide_set() && a.get_id() != "help" && a.get_id() != "version")
        .collect();
    if !args.is_empty() {
        out.push_str("| argument | value | default | meaning |\n|---|---|---|---|\n");
        for a in args {
            let flag = match (a.get_long(), a.get_short()) {
                (Some(l), Some(s)) => format!("`-{s}`, `--{l}`"),
                (Some(l), None) => format!("`--{l}`"),
                (None, Some(s)) => format!("`-{s}`"),
                (None, None) => format!("`{}`", a.get_id()),
            };
            let takes = a.get_num_args().is_some_and(|n| n.takes_values());
            let value = if takes {
                a.get_value_names()
                    .map(|v| {
                        v.iter()
                            .map(|s| format!("`{s}`"))
                            .collect::<Vec<_>>()
                            .join(" ")
                    })
                    .unwrap_or_else(|| format!("`{}`", a.get_id().as_str().to_uppercase()))
            } else {
                String::new()
            };
            let default = a
                .get_default_values()
                .iter()
                .map(|v| format!("`{}`", v.to_string_lossy()))
                .collect::<Vec<_>>()
                .join(", ");
            let mut help = a
                .get_long_help()
                .or(a.get_help())
                .map(|h| cell(&h.to_string()))
                .unwrap_or_default();
            let values: Vec<String> = a
                .get_possible_values()
                .iter()
                .filter(|v| !v.is_hide_set())
                .map(|v| match v.get_help() {
                    Some(h) => format!("`{}`: {}", v.get_name(), cell(&h.to_string())),
                    None => format!("`{}`", v.get_name()),
                })
                .collect();
            if !help.is_empty() && !help.ends_with('.') {
                help.push('.');
            }
            if takes && !values.is_empty() {
                help.push_str(&format!(" Values: {}.", values.join("; ")));
            }
            if a.is_required_set() {
                help.push_str(" Required.");
            }
            out.push_str(&format!("| {flag} | {value} | {default} | {help} |\n"));
        }
    }
    let mut subs: Vec<clap::Command> = cmd
        .get_subcommands()
        .filter(|s| !s.is_hide_set() && s.get_name() != "help")
        .cloned()
        .collect();
    for s in &mut subs {
        let sub_name = format!("{name} {}", s.get_name());
        render_command(out, s, &sub_name);
    }
}
