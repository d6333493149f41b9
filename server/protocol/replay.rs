//! The `/ws` protocol of `tracksight replay`: the dashboard watches a recording. The
//! recorded messages go out as they were recorded; around them, a `hello` that names the
//! file, `replay` status messages, and the one thing a client may send: `replay` {`play`,
//! `seek`, `speed`}. Nothing goes to any robot.

use super::{DecodeError, ErrorMsg, Greeting, TerrainInfo};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// What a replay's client sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReplayClientMsg {
    /// Any of: play or pause, jump to `seek` seconds from the start, play at `speed`.
    Replay {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        play: Option<bool>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        seek: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        speed: Option<f64>,
    },
}

/// Reads one replay client message; a live server's message type gets code `replay`
/// (this server drives nothing). Never panics.
pub fn decode(text: &str, file: &str) -> Result<ReplayClientMsg, DecodeError> {
    let err = |code, message: String| DecodeError { code, message };
    let value: Value =
        serde_json::from_str(text).map_err(|e| err("bad_json", format!("not JSON: {e}")))?;
    match value.as_object().and_then(|o| o.get("type")) {
        Some(Value::String(k)) if k == "replay" => {}
        Some(Value::String(other)) => {
            return Err(err(
                "replay",
                format!(
                    "{other:?}: this is a replay of {file}: nothing goes to any robot (send {{\"type\": \"replay\", \"play\", \"seek\", \"speed\"}})"
                ),
            ))
        }
        _ => {
            return Err(err(
                "bad_message",
                "expected a JSON object with a \"type\" field".into(),
            ))
        }
    }
    serde_json::from_value(value).map_err(|e| err("bad_field", format!("replay: {e}")))
}

/// What a replay's server sends besides the recorded messages.
#[derive(Debug, Clone, Serialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ReplayServerMsg {
    Hello(Box<ReplayHello>),
    Replay(ReplayStatus),
    Error(ErrorMsg),
}

impl ReplayServerMsg {
    pub fn to_text(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    pub fn error(code: &str, message: impl std::fmt::Display) -> Self {
        ReplayServerMsg::Error(ErrorMsg::new(code, message))
    }
}

/// A replay session's first message: a live `hello` as a watcher of nobody, plus the file.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ReplayHello {
    /// Nobody controls a recording: `controller` is null.
    #[serde(flatten)]
    pub greeting: Greeting,
    /// The robot description the recording carries, as it was recorded.
    pub robot: Value,
    pub terrain: TerrainInfo,
    pub replay: ReplayInfo,
}

#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ReplayInfo {
    pub file: String,
    /// Seconds of log time.
    pub duration: f64,
    pub messages: usize,
    /// The file has no summary (the server did not stop cleanly).
    pub cut: bool,
}

/// Where playback is: 4 Hz while playing and after every change.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ReplayStatus {
    pub file: String,
    pub playing: bool,
    pub speed: f64,
    /// Playhead, seconds from the start.
    pub t: f64,
    pub duration: f64,
    /// Index of the next message.
    pub index: usize,
    pub messages: usize,
    pub cut: bool,
}
