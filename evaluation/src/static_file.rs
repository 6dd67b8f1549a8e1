//! The `static.json` file of tuned static gains: reading it, and reading the six gains by name
//! from a JSON object (as `schedule.json` holds them too), every gain checked against its range.

use std::path::{Path, PathBuf};

use serde_json::Value;

use quadgain_mdp::gains::{GAIN_NAMES, GainError, Gains};
use quadgain_protocol::action_map::GainRanges;

/// Why a `static.json` could not be used.
#[derive(Debug, thiserror::Error)]
pub enum StaticFileError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not JSON.
    #[error("{path}: not valid JSON: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde_json's message.
        message: String,
    },
    /// A field is missing or of the wrong type.
    #[error("{path}: {field}: {message}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `gains.kpw`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A gain is not finite or outside its SPEC range.
    #[error("{path}: {field}: {source}")]
    Gain {
        /// The file.
        path: PathBuf,
        /// The object holding the gains, e.g. `gains` or `schedule.far`.
        field: String,
        /// Which gain and its range.
        source: GainError,
    },
}

/// Read the gains of a `static.json` (as [`crate::tune::tune`] writes it): `gains` must hold the six
/// numbers by name, each inside its SPEC range; the other fields are not needed.
pub fn load_static(path: &Path) -> Result<Gains, StaticFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| StaticFileError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    static_from_str(&text, path)
}

/// [`load_static`] of the text of a `static.json`; `path` names it in errors.
pub fn static_from_str(text: &str, path: &Path) -> Result<Gains, StaticFileError> {
    let doc: Value = serde_json::from_str(text).map_err(|e| StaticFileError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    gains_from_json(doc.get("gains"), "gains", path)
}

/// The six gains by name in `value` (the JSON object at `field` of the file `path`), each
/// inside its SPEC range; errors name the file and the field.
pub fn gains_from_json(
    value: Option<&Value>,
    field_name: &str,
    path: &Path,
) -> Result<Gains, StaticFileError> {
    let field = |field: &str, message: String| StaticFileError::Field {
        path: path.to_path_buf(),
        field: field.to_owned(),
        message,
    };
    let gains = value
        .ok_or_else(|| {
            field(
                field_name,
                "missing (an object of the six gains by name)".into(),
            )
        })?
        .as_object()
        .ok_or_else(|| field(field_name, "not an object of the six gains by name".into()))?;
    if let Some(extra) = gains.keys().find(|k| !GAIN_NAMES.contains(&k.as_str())) {
        return Err(field(
            &format!("{field_name}.{extra}"),
            format!("not a gain (expected {})", GAIN_NAMES.join(", ")),
        ));
    }
    let ranges = GainRanges::SPEC.to_array();
    let mut values = [0.0; 6];
    for (i, name) in GAIN_NAMES.iter().enumerate() {
        let range = format!("allowed range [{}, {}]", ranges[i].lo, ranges[i].hi);
        let f = format!("{field_name}.{name}");
        let v = gains
            .get(*name)
            .ok_or_else(|| field(&f, format!("missing ({range})")))?;
        values[i] = v
            .as_f64()
            .ok_or_else(|| field(&f, format!("{v} is not a number ({range})")))?;
    }
    Gains::try_new(values, &GainRanges::SPEC).map_err(|source| StaticFileError::Gain {
        path: path.to_path_buf(),
        field: field_name.to_owned(),
        source,
    })
}
