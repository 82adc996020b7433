//! The words every floor shares: a mission's state, the lifecycle actions an
//! operator takes on it, and the legal moves between them. A leaf: the
//! store, the mission runtime and the API all import it, it imports none of
//! them.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// A mission's state, as stored and as the API shows it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum MissionState {
    Draft,
    Running,
    Paused,
    /// Running or paused when the server stopped; waits for an operator's resume.
    Interrupted,
    Completed,
    Aborted,
    Failed,
}

impl MissionState {
    pub const ALL: [MissionState; 7] = [
        MissionState::Draft,
        MissionState::Running,
        MissionState::Paused,
        MissionState::Interrupted,
        MissionState::Completed,
        MissionState::Aborted,
        MissionState::Failed,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            MissionState::Draft => "draft",
            MissionState::Running => "running",
            MissionState::Paused => "paused",
            MissionState::Interrupted => "interrupted",
            MissionState::Completed => "completed",
            MissionState::Aborted => "aborted",
            MissionState::Failed => "failed",
        }
    }

    /// A run has ended in this state and nothing can change it.
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            MissionState::Completed | MissionState::Aborted | MissionState::Failed
        )
    }

    /// The state `action` leads to from this one, or why it cannot be taken.
    pub fn apply(self, action: Lifecycle) -> Result<MissionState, Conflict> {
        use Lifecycle as L;
        use MissionState as S;
        match (self, action) {
            (S::Draft, L::Start) => Ok(S::Running),
            (S::Running, L::Pause) => Ok(S::Paused),
            (S::Paused | S::Interrupted, L::Resume) => Ok(S::Running),
            (S::Running | S::Paused | S::Interrupted, L::Abort) => Ok(S::Aborted),
            (from, action) => Err(Conflict { from, action }),
        }
    }
}

impl fmt::Display for MissionState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A state name that is not one of [`MissionState`]'s.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown mission state {0:?}")]
pub struct UnknownState(pub String);

impl FromStr for MissionState {
    type Err = UnknownState;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        MissionState::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| UnknownState(s.to_string()))
    }
}

/// What an operator does to a mission.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Lifecycle {
    Start,
    Pause,
    Resume,
    Abort,
}

impl Lifecycle {
    pub const ALL: [Lifecycle; 4] = [
        Lifecycle::Start,
        Lifecycle::Pause,
        Lifecycle::Resume,
        Lifecycle::Abort,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Lifecycle::Start => "start",
            Lifecycle::Pause => "pause",
            Lifecycle::Resume => "resume",
            Lifecycle::Abort => "abort",
        }
    }
}

impl fmt::Display for Lifecycle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Lifecycle {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Lifecycle::ALL
            .into_iter()
            .find(|a| a.as_str() == s)
            .ok_or_else(|| format!("unknown action {s:?} (start, pause, resume or abort)"))
    }
}

/// An action the mission's state does not allow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conflict {
    pub from: MissionState,
    pub action: Lifecycle,
}

impl Conflict {
    /// The operator's explanation, naming the mission.
    pub fn message(&self, id: i64) -> String {
        let from = self.from;
        match self.action {
            Lifecycle::Start => format!("mission {id} is {from}, only a draft can be started"),
            Lifecycle::Pause if from == MissionState::Paused => {
                format!("mission {id} is already paused")
            }
            Lifecycle::Pause | Lifecycle::Abort => format!("mission {id} is {from}, not running"),
            Lifecycle::Resume if from == MissionState::Running => {
                format!("mission {id} is running, not paused")
            }
            Lifecycle::Resume => format!("mission {id} is {from}, not paused or interrupted"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_words_are_refused() {
        for s in MissionState::ALL {
            assert_eq!(s.as_str().parse::<MissionState>(), Ok(s));
            assert_eq!(
                serde_json::to_value(s).unwrap(),
                serde_json::json!(s.as_str())
            );
        }
        for a in Lifecycle::ALL {
            assert_eq!(a.as_str().parse::<Lifecycle>(), Ok(a));
        }
        assert!("Running".parse::<MissionState>().is_err());
        // the old `_ => abort`: an unexpected word is not an abort
        assert!("stop".parse::<Lifecycle>().is_err());
        assert!("".parse::<Lifecycle>().is_err());
    }

    /// Every (state, action) pair: exactly the legal ones are allowed.
    #[test]
    fn the_transition_table() {
        use Lifecycle as L;
        use MissionState as S;
        let legal = [
            (S::Draft, L::Start, S::Running),
            (S::Running, L::Pause, S::Paused),
            (S::Paused, L::Resume, S::Running),
            (S::Interrupted, L::Resume, S::Running),
            (S::Running, L::Abort, S::Aborted),
            (S::Paused, L::Abort, S::Aborted),
            (S::Interrupted, L::Abort, S::Aborted),
        ];
        for s in S::ALL {
            for a in L::ALL {
                let want = legal
                    .iter()
                    .find(|(f, x, _)| *f == s && *x == a)
                    .map(|l| l.2);
                match (s.apply(a), want) {
                    (Ok(to), Some(w)) => assert_eq!(to, w),
                    (Err(c), None) => {
                        assert_eq!((c.from, c.action), (s, a));
                        assert!(c.message(7).contains("mission 7"));
                    }
                    (got, want) => panic!("{s} + {a}: {got:?}, want {want:?}"),
                }
            }
        }
        for s in S::ALL.into_iter().filter(|s| s.is_terminal()) {
            assert!(L::ALL.into_iter().all(|a| s.apply(a).is_err()));
        }
    }
}
