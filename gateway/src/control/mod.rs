//! The slave's control algorithms as pure code: no I/O, no clock (time and dt are passed in).
//!
//! GOTO (paper section 2.2): [`spline_path`] builds the path, [`pd_steering`] follows it
//! (Eq. 25), [`risk_index`] rates the master (Eqs. 2-4), [`avoidance`] slows down or changes the
//! pathway (Eqs. 26-28), [`goto`] ties them together. FOLLOW (section 2.3): [`point_follower`]
//! gives the errors to the target point (Eq. 5), [`sliding_mode`] (Eqs. 6-13) and [`pd_follow`]
//! (Eqs. 29-30) the control laws, [`follow_controller`] the common trait.
//! [`master_predictor`] dead-reckons the master between its 2 Hz statuses; [`fleet_risk`] picks
//! the most dangerous of the master and the other slaves of a fleet, [`right_of_way`] says
//! which of two slaves yields, [`slot_way`] what a FOLLOW slave on its way to its slot yields
//! to.
//!
//! Conventions: X east, Y north, heading from north clockwise (rad); steering > 0 turns right;
//! lateral errors > 0 = right of the reference line.

pub mod avoidance;
pub mod error;
pub mod fleet_risk;
pub mod follow_controller;
pub mod goto;
pub mod intent;
pub mod master_predictor;
pub mod pd_follow;
pub mod pd_steering;
pub mod point_follower;
pub mod pose;
pub mod right_of_way;
pub mod risk_index;
pub mod sliding_mode;
pub mod slot_way;
pub mod spline_path;
pub mod vehicle;

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod closed_loop_tests;

pub use avoidance::{AvoidanceMode, AvoidanceParams, MasterLine, Operation, TurnSide};
pub use error::ControlError;
pub use fleet_risk::{Threat, Vehicle, most_dangerous};
pub use follow_controller::{
    FollowController, FollowInput, FollowOutput, PdFollow, SlidingModeFollow, SlidingModeGains,
};
pub use goto::{GotoConfig, GotoController, GotoOutput};
pub use master_predictor::{MasterEstimate, MasterPredictor, MasterPredictorConfig, MasterStatus};
pub use pd_follow::PdFollowGains;
pub use pd_steering::{PdSteering, PdSteeringGains};
pub use point_follower::FollowErrors;
pub use pose::{Pose, wrap_angle};
pub use risk_index::RiskParams;
pub use sliding_mode::{LateralSmcGains, SpacingSmcGains};
pub use slot_way::slot_way_threat;
pub use spline_path::{PathProjection, SplinePath};
pub use vehicle::{VehicleGeometry, VehicleMotion};
