//! What a neighbour is: the vehicles around this slave as the link reports them. The master
//! sends its state `M` at 2 Hz; between statuses the predictor dead-reckons it (paper section
//! 2.2). Liveness of a status is on our own clock (the time it was accepted), never its stamp.

use crate::control::{
    ControlError, MasterEstimate, MasterPredictor, MasterPredictorConfig, MasterStatus,
};

/// The neighbours this slave knows of.
#[derive(Debug, Clone)]
pub struct Neighbours {
    predictor: MasterPredictor,
    /// Our time of the last master status (M) the predictor accepted.
    last_status_rx: Option<f64>,
}

impl Neighbours {
    /// No neighbour seen yet.
    pub fn new(predictor: MasterPredictorConfig) -> Result<Self, ControlError> {
        Ok(Self {
            predictor: MasterPredictor::new(predictor)?,
            last_status_rx: None,
        })
    }

    /// A master status received at our time `t`; a rejected one changes nothing.
    pub fn on_master_status(&mut self, status: MasterStatus, t: f64) -> Result<(), ControlError> {
        self.predictor.update(status, t)?;
        self.last_status_rx = Some(t);
        Ok(())
    }

    /// Whether any master status was accepted.
    pub fn has_master_status(&self) -> bool {
        self.predictor.last_status().is_some()
    }

    /// Seconds since the last accepted master status at `t` (infinite before the first).
    pub fn master_status_age(&self, t: f64) -> f64 {
        self.last_status_rx.map_or(f64::INFINITY, |rx| t - rx)
    }

    /// The master predicted to `t`, `latency_s` being the link's latency.
    pub fn master_at(&self, t: f64, latency_s: f64) -> Option<MasterEstimate> {
        self.predictor.predict(t, latency_s)
    }
}
