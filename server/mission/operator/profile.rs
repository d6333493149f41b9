//! Who drives in a study trial: the operator profiles and the traits drawn from them.

use rand::{rngs::StdRng, Rng};

/// The operator's traits for one trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Traits {
    pub profile: Profile,
    pub reaction_s: f64,
    /// Cruise speed (m/s).
    pub speed_mps: f64,
    /// The clearance it leaves to obstacles beyond the robot's half width (m).
    pub margin_m: f64,
    /// Standard deviation of its steering error (rad/s).
    pub steer_sd: f64,
}

/// Kinds of operator (`study run --operator scripted:PROFILE`), so that no result rests on
/// one: how fast they drive, how soon they react, how much room they leave and how
/// steadily they steer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// Slow, late to react (0.8 to 1.5 s), wide berths, steady hands.
    Cautious,
    /// The seed's operators as the study modelled them first (0.4 to 0.9 s).
    Typical,
    /// Fast, quick to react (0.3 to 0.6 s), tight lines, a wandering stick.
    Aggressive,
}

impl Profile {
    pub const ALL: [Profile; 3] = [Profile::Cautious, Profile::Typical, Profile::Aggressive];

    pub fn name(self) -> &'static str {
        match self {
            Profile::Cautious => "cautious",
            Profile::Typical => "typical",
            Profile::Aggressive => "aggressive",
        }
    }

    pub fn parse(s: &str) -> Option<Profile> {
        Profile::ALL.into_iter().find(|p| p.name() == s)
    }
}

impl Traits {
    /// Drawn for a trial of `profile` (each profile's ranges: reaction, cruise speed,
    /// clearance, steering noise).
    pub fn draw(rng: &mut StdRng, profile: Profile) -> Traits {
        let (reaction, speed, margin, steer_sd) = match profile {
            Profile::Cautious => ((0.8, 1.5), (0.3, 0.45), (0.15, 0.3), 0.08),
            Profile::Typical => ((0.4, 0.9), (0.4, 0.6), (0.05, 0.25), 0.12),
            Profile::Aggressive => ((0.3, 0.6), (0.55, 0.8), (0.03, 0.12), 0.2),
        };
        Traits {
            profile,
            reaction_s: rng.random_range(reaction.0..reaction.1),
            speed_mps: rng.random_range(speed.0..speed.1),
            margin_m: rng.random_range(margin.0..margin.1),
            steer_sd,
        }
    }

    /// Drawn for a trial: the profile given, else one of the three at random.
    pub fn draw_for(rng: &mut StdRng, profile: Option<Profile>) -> Traits {
        let profile = profile.unwrap_or_else(|| Profile::ALL[rng.random_range(0..3)]);
        Traits::draw(rng, profile)
    }
}
