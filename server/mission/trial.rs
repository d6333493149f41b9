//! One trial's result, as the study files and the live trials file keep it.

use super::referee::{End, Referee};
use super::Condition;
use serde::{Deserialize, Serialize};

/// One trial's result: one JSON line of a study file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Trial {
    /// Names the trial for a rating given after it (live trials).
    #[serde(default)]
    pub id: Option<String>,
    pub mission: String,
    pub condition: Condition,
    /// `scripted`, or the operator's name.
    pub operator: String,
    /// The trial's seed (placements, operator traits, sensor noise), if scripted.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Mission time when the last object was found, or when the trial ended (s).
    pub time_s: f64,
    pub found: usize,
    pub objects: usize,
    pub collisions: u32,
    pub failures: u32,
    /// `all_found`, `time_up` or `aborted`.
    pub end: String,
    /// The scripted operator's reaction time (s).
    #[serde(default)]
    pub reaction_s: Option<f64>,
    /// The operator's rating of the assistance, 0 to 5, and comment, if given.
    #[serde(default)]
    pub rating: Option<f64>,
    #[serde(default)]
    pub comment: Option<String>,
    /// What the referee counted, in order.
    #[serde(default)]
    pub events: Vec<serde_json::Value>,
}

impl Trial {
    /// A trial from the referee's count.
    pub fn of(referee: &Referee, operator: &str, seed: Option<u64>) -> Trial {
        let st = referee.status();
        let found = st.found();
        let time_s = match st.end {
            Some(End::AllFound) => st
                .objects
                .iter()
                .filter_map(|o| o.found_s)
                .fold(0.0, f64::max),
            _ => st.t,
        };
        Trial {
            id: None,
            mission: st.mission.clone(),
            condition: st.condition,
            operator: operator.into(),
            seed,
            time_s,
            found,
            objects: st.objects.len(),
            collisions: st.collisions,
            failures: st.failures,
            end: match st.end {
                Some(End::AllFound) => "all_found",
                Some(End::TimeUp) => "time_up",
                Some(End::Aborted) | None => "aborted",
            }
            .into(),
            reaction_s: None,
            rating: None,
            comment: None,
            events: referee
                .events()
                .iter()
                .filter_map(|e| serde_json::to_value(e).ok())
                .collect(),
        }
    }
}
