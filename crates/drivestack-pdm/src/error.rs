//! Errors of the scorer: every one names the file (when there is one) and the field at fault.
//!
//! The variants that wrap the error of a map, a metric cache or a planner (`Map`, `MetricCache`, `Planner`)
//! show its message in their own and keep it in the field `error`, not as [`std::error::Error::source`]: an
//! error chain printed in full (`anyhow`'s `{:#}`) would repeat it.

use drivestack_scene::dataset::DatasetError;
use std::path::PathBuf;

/// What can go wrong reading a metric cache or scoring a trajectory. Bad input never panics.
#[derive(Debug, thiserror::Error)]
pub enum PdmError {
    /// The file could not be read or written.
    #[error("{}: {source}", file.display())]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The JSON does not parse or does not match the metric-cache schema (`field` is the JSON path).
    #[error("{}field `{field}`: {message}", prefix(file))]
    Json { file: Option<PathBuf>, field: String, message: String },
    /// A value parsed but is not usable (non-finite, wrong length, inconsistent); `field` is the JSON path.
    #[error("{}field `{field}`: {message}", prefix(file))]
    Invalid { file: Option<PathBuf>, field: String, message: String },
    /// The dataset could not be read (its error names the file).
    #[error(transparent)]
    Dataset(Box<DatasetError>),
    /// A map that scenes name could not be loaded from the dataset.
    #[error("map {map:?}: {error}")]
    Map {
        /// The map's name.
        map: String,
        /// Why it could not be loaded.
        error: Box<DatasetError>,
    },
    /// A scene names a map that is not loaded.
    #[error("unknown map {map:?}")]
    UnknownMap {
        /// The map's name.
        map: String,
    },
    /// A scene's metric cache could not be built.
    #[error("metric cache: {error}")]
    MetricCache {
        /// Why.
        error: Box<PdmError>,
    },
    /// An observation has no current frame to plan from.
    #[error("the observation has no current frame")]
    NoCurrentFrame,
    /// A planner asked for the whole scene ([`crate::evaluate::PlanInput::full_scene`]) without requiring it
    /// ([`crate::evaluate::ScenePlanner::requires_scene`]).
    #[error("this planner reads the whole scene, but requires_scene() is false")]
    SceneNotGiven,
    /// A PDM-Closed trajectory lacks a state at a sample time of the 8-pose plan.
    #[error("the PDM-Closed trajectory has no state at t = {t} s")]
    MissingReferenceState {
        /// The sample time in seconds.
        t: f64,
    },
    /// A planner could not plan a scene. `error` is the planner's own error, whatever its type (another
    /// `PdmError`, a model's or training crate's error, or a message); match it or downcast it to read it.
    #[error("planner {planner}: {error}")]
    Planner {
        /// The planner's [`crate::evaluate::ScenePlanner::name`].
        planner: String,
        /// Why it could not plan.
        error: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl PdmError {
    /// An [`PdmError::Invalid`] without a file (the caller may attach one with [`PdmError::in_file`]).
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        PdmError::Invalid { file: None, field: field.into(), message: message.into() }
    }

    /// The same error, attributed to `file` (when it has none yet).
    pub fn in_file(self, file: impl Into<PathBuf>) -> Self {
        match self {
            PdmError::Invalid { file: None, field, message } => {
                PdmError::Invalid { file: Some(file.into()), field, message }
            }
            PdmError::Json { file: None, field, message } => PdmError::Json { file: Some(file.into()), field, message },
            other => other,
        }
    }

    /// A [`PdmError::Planner`]: `planner` could not plan, because of `error` (any error type, or a message).
    pub fn planner(planner: impl Into<String>, error: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        PdmError::Planner { planner: planner.into(), error: error.into() }
    }

    /// The same error, attributed to `planner`: wrapped in a [`PdmError::Planner`] unless it is one already
    /// (a planner that passes its own error through names itself).
    pub fn for_planner(self, planner: impl Into<String>) -> Self {
        match self {
            e @ PdmError::Planner { .. } => e,
            other => PdmError::planner(planner, other),
        }
    }

    /// The JSON path of the offending field, when the error has one.
    pub fn field(&self) -> Option<&str> {
        match self {
            PdmError::Json { field, .. } | PdmError::Invalid { field, .. } => Some(field),
            PdmError::MetricCache { error } => error.field(),
            _ => None,
        }
    }
}

impl From<DatasetError> for PdmError {
    fn from(e: DatasetError) -> Self {
        PdmError::Dataset(Box::new(e))
    }
}

pub type Result<T, E = PdmError> = std::result::Result<T, E>;

fn prefix(file: &Option<PathBuf>) -> String {
    file.as_ref().map(|f| format!("{}: ", f.display())).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::PdmError;

    #[test]
    fn planner_errors_name_the_planner_once() {
        let own = PdmError::NoCurrentFrame.for_planner("cv");
        assert!(matches!(&own, PdmError::Planner { planner, .. } if planner == "cv"), "{own:?}");
        assert_eq!(own.to_string(), "planner cv: the observation has no current frame");
        // An error a planner attributed itself (here a foreign message) is kept as it is.
        let passed = PdmError::planner("actor", "action tokens [1]: too short").for_planner("other");
        assert_eq!(passed.to_string(), "planner actor: action tokens [1]: too short");
        let PdmError::Planner { error, .. } = PdmError::planner("p", PdmError::SceneNotGiven) else { unreachable!() };
        assert!(matches!(error.downcast_ref::<PdmError>(), Some(PdmError::SceneNotGiven)));
    }

    #[test]
    fn a_metric_cache_error_keeps_its_field() {
        let e = PdmError::MetricCache { error: Box::new(PdmError::invalid("scene.frames", "no current frame")) };
        assert_eq!(e.field(), Some("scene.frames"));
        assert_eq!(e.to_string(), "metric cache: field `scene.frames`: no current frame");
        assert_eq!(PdmError::UnknownMap { map: "m".into() }.to_string(), "unknown map \"m\"");
    }
}
