//! A section kept as data (`[controller.scheme]`, `[sensor.render]`) parsed into the type of the
//! crate that owns it, with the error naming the file and the dotted field as a load error does.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::ScenarioError;

/// `table`, the section at dotted path `field` of `file`, as a `T`. A serde error (unknown key,
/// wrong type, unknown variant) names the offending key under `field` where it can be told from
/// the table; a missing key is named by the message itself (`missing field `lambda``).
pub fn parse_section<T: DeserializeOwned>(
    file: &Path,
    field: &str,
    table: &toml::Table,
) -> Result<T, ScenarioError> {
    toml::Value::Table(table.clone())
        .try_into::<T>()
        .map_err(|e| {
            let message = e.message().to_owned();
            let at = crate::validate::find_in_table(table, &message)
                .map_or_else(|| field.to_owned(), |rel| format!("{field}.{rel}"));
            ScenarioError::Invalid {
                file: file.to_path_buf(),
                field: at,
                reason: message,
            }
        })
}
