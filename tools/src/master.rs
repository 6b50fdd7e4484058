//! The master tractor as the bench sees it: it drives its straight path on its speed schedule,
//! broadcasts its state (`M`) every status period, sends the scenario's command (and its second
//! one, `leave`, issue 13), asks for the slave's situation (`R`) now and then, and all of it
//! reaches the slave after the link delay.
//! In lockstep it is also the bench clock (see `dbc::bench_sync`).

use crate::scenario::{Command, Scenario};
use dbc::Frame;
use dbc::bench_sync::{BENCH_ADDRESS, Sync};
use dbc::geo::LocalTangentPlane;
use gateway::link::{Addressed, Datagram, LinkMessage, NodeId, Signer, Verifier};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// How often the master asks for the slave's situation, s.
pub const SITUATION_PERIOD_S: f64 = 10.0;

/// One row of the master's truth log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterRow {
    /// Step.
    pub step: u32,
    /// Time, s.
    pub t: f64,
    /// East, m.
    pub x: f64,
    /// North, m.
    pub y: f64,
    /// Heading, rad.
    pub heading: f64,
    /// Speed, m/s.
    pub speed: f64,
}

/// A lossy, jittery WLAN between master and slave (fault tests): each datagram is lost with
/// probability `loss`, independently, or delivered after a delay drawn uniformly from
/// `[delay_min_s, delay_max_s]` (so datagrams may overtake each other).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkModel {
    /// Seed of the loss and delay draws.
    pub seed: u64,
    /// Loss probability per datagram, [0, 1].
    pub loss: f64,
    /// Shortest delay, s.
    pub delay_min_s: f64,
    /// Longest delay, s.
    pub delay_max_s: f64,
}

/// One datagram the master sent through a [`LinkModel`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkEvent {
    /// Send time, s.
    pub sent_t: f64,
    /// Delivery time, s (`None`: lost).
    pub delivered_t: Option<f64>,
    /// The message header.
    pub header: &'static str,
}

/// The master's motion and messages.
#[derive(Debug)]
pub struct MasterSim {
    sc: Scenario,
    ltp: LocalTangentPlane,
    s: f64,
    t: f64,
    next_status: f64,
    next_situation: f64,
    command_sent: bool,
    /// The second command (`Scenario::leave`) has gone out: it is the one in force.
    leave_sent: bool,
    in_flight: VecDeque<(f64, LinkMessage)>,
    epoch_s: f64,
    stopped: bool,
    reissued: u64,
    last_reissue_t: Option<f64>,
    link: Option<(LinkModel, ChaCha8Rng)>,
    events: Vec<LinkEvent>,
    reply_verifier: Option<Verifier>,
    plain_replies: bool,
}

impl MasterSim {
    /// A master for `sc`, positions converted about the field origin `ltp`.
    pub fn new(sc: &Scenario, ltp: LocalTangentPlane) -> Self {
        Self {
            sc: sc.clone(),
            ltp,
            s: 0.0,
            t: 0.0,
            next_status: 0.0,
            next_situation: sc.command_at_s + SITUATION_PERIOD_S,
            command_sent: false,
            leave_sent: false,
            // Room for every message a link delay can hold in flight at once (a step then
            // allocates nothing; more would only grow it).
            in_flight: VecDeque::with_capacity(16),
            epoch_s: 0.0,
            stopped: false,
            reissued: 0,
            last_reissue_t: None,
            link: None,
            events: Vec::new(),
            reply_verifier: None,
            plain_replies: false,
        }
    }

    /// Send everything through a lossy, jittery link (fault tests); every datagram is logged.
    pub fn set_link_model(&mut self, model: LinkModel) {
        self.link = Some((model, ChaCha8Rng::seed_from_u64(model.seed)));
    }

    /// The datagrams sent through the link model, in send order.
    pub fn link_events(&self) -> &[LinkEvent] {
        &self.events
    }

    /// Check the slave's replies with `v` (authenticated link; bind it to the slave's id).
    pub fn set_reply_verifier(&mut self, v: Verifier) {
        self.reply_verifier = Some(v);
        self.plain_replies = false;
    }

    /// Take the slave's replies as plain messages (insecure link).
    pub fn accept_plain_replies(&mut self) {
        self.reply_verifier = None;
        self.plain_replies = true;
    }

    /// Commands re-issued after the slave reported a link-timeout stop.
    pub fn reissued(&self) -> u64 {
        self.reissued
    }

    /// The command in force: the scenario's second one once sent, else its first.
    pub fn command_in_force(&self) -> Command {
        match self.sc.leave {
            Some(l) if self.leave_sent => l.command,
            _ => self.sc.command,
        }
    }

    /// The command in force, stamped `t`.
    fn command(&self, t: f64) -> LinkMessage {
        match self.command_in_force() {
            Command::Follow {
                distance_m,
                angle_deg,
            } => LinkMessage::FollowCommand {
                t: self.epoch_s + t,
                distance_m,
                offset_angle_deg: angle_deg,
            },
            Command::Goto { x, y, heading_deg } => {
                let (lat, lon) = self.ltp.to_wgs84(x, y);
                LinkMessage::GotoCommand {
                    t: self.epoch_s + t,
                    lat_deg: lat,
                    lon_deg: lon,
                    heading_deg: heading_deg.rem_euclid(360.0) % 360.0,
                }
            }
        }
    }

    /// Put `msg`, sent at `sent_t`, on the link: after the scenario's delay, or through the
    /// link model (lost, or delayed and possibly reordered).
    fn send(&mut self, sent_t: f64, msg: LinkMessage) {
        let at = match &mut self.link {
            None => sent_t + self.sc.link_delay_s,
            Some((m, rng)) => {
                let lost = rng.random::<f64>() < m.loss;
                let delay = m.delay_min_s + rng.random::<f64>() * (m.delay_max_s - m.delay_min_s);
                self.events.push(LinkEvent {
                    sent_t,
                    delivered_t: (!lost).then_some(sent_t + delay),
                    header: msg.header(),
                });
                if lost {
                    return;
                }
                sent_t + delay
            }
        };
        // Keep the queue in arrival order (stable for equal times).
        let i = self
            .in_flight
            .iter()
            .position(|(a, _)| *a > at)
            .unwrap_or(self.in_flight.len());
        self.in_flight.insert(i, (at, msg));
    }

    /// A reply datagram from the slave at `t`. An SS the master did not ask for (it sent no
    /// CS) means the slave stopped on a link timeout: the master re-issues the command in force, at
    /// most once per status period. After the master's own CS nothing is re-issued.
    /// Returns true when the reply was authentic and well formed.
    pub fn on_reply(&mut self, bytes: &[u8], t: f64) -> bool {
        let msg = match (&mut self.reply_verifier, self.plain_replies) {
            (Some(v), _) => v.verify(bytes).ok().map(|v| v.message),
            (None, true) => LinkMessage::parse(bytes).ok(),
            (None, false) => None,
        };
        let Some(msg) = msg else { return false };
        if let LinkMessage::StopStatus { .. } = msg
            && self.command_sent
            && !self.stopped
            && self
                .last_reissue_t
                .is_none_or(|l| t - l >= self.sc.status_period_s - 1e-9)
        {
            self.last_reissue_t = Some(t);
            self.reissued += 1;
            let cmd = self.command(t);
            self.send(t, cmd);
        }
        true
    }

    /// Stamp messages with `epoch_s + t` instead of `t` (realtime: both tractors share GNSS /
    /// UNIX time, so the slave can age the master's status; lockstep keeps 0).
    pub fn set_epoch(&mut self, epoch_s: f64) {
        self.epoch_s = epoch_s;
    }

    fn tau(&self, t: f64) -> f64 {
        (t - self.sc.command_at_s).max(0.0)
    }

    /// The speed at `t`: standing until the command, then the schedule.
    pub fn speed_at(&self, t: f64) -> f64 {
        if t < self.sc.command_at_s {
            0.0
        } else {
            self.sc.master.speed.at(self.tau(t))
        }
    }

    /// Current truth.
    pub fn row(&self, step: u32) -> MasterRow {
        let h = self.sc.master.heading_deg.to_radians();
        MasterRow {
            step,
            t: self.t,
            x: self.sc.master.x + self.s * h.sin(),
            y: self.sc.master.y + self.s * h.cos(),
            heading: h,
            speed: self.speed_at(self.t),
        }
    }

    /// Advance to `t` (straight path: exact midpoint integration of the speed).
    pub fn advance(&mut self, t: f64) {
        if t > self.t {
            let mid = 0.5 * (self.t + t);
            self.s += self.speed_at(mid) * (t - self.t);
            self.t = t;
        }
    }

    /// Messages whose delivery time has come at `t` (after `advance(t)`).
    pub fn due(&mut self, t: f64) -> Vec<LinkMessage> {
        let mut out = Vec::new();
        self.due_into(t, &mut out);
        out
    }

    /// [`Self::due`] appending to `out` (a lockstep step reuses one buffer).
    pub fn due_into(&mut self, t: f64, out: &mut Vec<LinkMessage>) {
        while self.next_status <= t + 1e-9 {
            // The state at the status time, delivered `delay` later.
            let r = self.row(0);
            let (lat, lon) = self.ltp.to_wgs84(r.x, r.y);
            let msg = LinkMessage::MasterState {
                t: self.epoch_s + self.next_status,
                lat_deg: lat,
                lon_deg: lon,
                heading_deg: r.heading.to_degrees().rem_euclid(360.0) % 360.0,
                speed_mps: r.speed,
            };
            self.send(self.next_status, msg);
            self.next_status += self.sc.status_period_s;
        }
        if !self.command_sent && t + 1e-9 >= self.sc.command_time_s() {
            self.command_sent = true;
            let msg = self.command(t);
            self.send(t, msg);
        }
        if let Some(l) = self.sc.leave
            && self.command_sent
            && !self.leave_sent
            && t + 1e-9 >= l.at_s
        {
            self.leave_sent = true;
            let msg = self.command(t);
            self.send(t, msg);
        }
        if t + 1e-9 >= self.next_situation {
            let msg = LinkMessage::SituationRequest {
                t: self.epoch_s + t,
            };
            self.send(t, msg);
            self.next_situation += SITUATION_PERIOD_S;
        }
        while let Some((at, _)) = self.in_flight.front() {
            if *at <= t + 1e-9 {
                if let Some((_, m)) = self.in_flight.pop_front() {
                    out.push(m);
                }
            } else {
                break;
            }
        }
    }

    /// A stop command to deliver now (fault tests). From now on nothing is re-issued.
    pub fn stop(&mut self, t: f64) -> LinkMessage {
        self.stopped = true;
        LinkMessage::StopCommand {
            t: self.epoch_s + t,
        }
    }
}

/// Signs (or, insecure, formats) the master's datagrams.
#[derive(Debug)]
pub enum MasterLink {
    /// HMAC-SHA256 envelope.
    Signed(Signer),
    /// Plain text (gateway started with --insecure).
    Plain,
}

impl MasterLink {
    /// The datagram for `m`.
    pub fn encode(&mut self, m: &LinkMessage) -> Option<Datagram> {
        self.encode_to(None, m)
    }

    /// The datagram for `m`, a command addressed to the fleet's slave `to` (other messages
    /// are broadcasts and carry no recipient).
    pub fn encode_to(&mut self, to: Option<NodeId>, m: &LinkMessage) -> Option<Datagram> {
        let to = to.filter(|_| m.is_command());
        match self {
            MasterLink::Signed(s) => s.sign_to(to, m).ok(),
            MasterLink::Plain => Addressed { to, message: *m }.format().ok(),
        }
    }
}

/// The master as the lockstep bench clock.
#[derive(Debug)]
pub struct MasterNode {
    /// The master.
    pub sim: MasterSim,
    link: MasterLink,
    dt: f64,
    sent: u16,
    awaiting: Option<u32>,
    truth: Vec<MasterRow>,
    keep_truth: bool,
    t: f64,
    replies: u64,
    recipient: Option<NodeId>,
    /// This step's messages and datagrams (buffers kept from step to step).
    msgs: Vec<LinkMessage>,
    dgs: Vec<Datagram>,
}

impl MasterNode {
    /// A clock of period `dt`.
    pub fn new(sim: MasterSim, link: MasterLink, dt: f64) -> Self {
        Self {
            sim,
            link,
            dt,
            sent: 0,
            awaiting: None,
            truth: Vec::new(),
            keep_truth: true,
            t: 0.0,
            replies: 0,
            recipient: None,
            msgs: Vec::new(),
            dgs: Vec::new(),
        }
    }

    /// Room for `steps` more truth rows (a run of known length then allocates nothing per
    /// step for them).
    pub fn reserve(&mut self, steps: usize) {
        if self.keep_truth {
            self.truth.reserve(steps);
        }
    }

    /// Address every command to the fleet's slave `to` (`None`: the pair's datagrams).
    pub fn set_recipient(&mut self, to: Option<NodeId>) {
        self.recipient = to;
    }

    /// Count `n` datagrams the bench clock relays to this lane's gateway before the next
    /// [`Self::begin_step`] (the other slaves' state broadcasts in a fleet), so its tick waits
    /// for them too.
    pub fn count_relayed(&mut self, n: u16) {
        self.sent = self.sent.wrapping_add(n);
    }

    /// Start step `k`: the datagrams to send now, then the tick frame to put on the bus.
    pub fn begin_step(&mut self, k: u32) -> (&[Datagram], Option<Frame>) {
        self.begin_step_with(k, &[], false)
    }

    /// Start step `k` as [`Self::begin_step`] does, with `extra` messages (a stop command, say)
    /// sent after the due ones; when `silent`, nothing is sent (fault tests) and the tick counts
    /// only what really went out, so the gateway's step never waits for a datagram that never comes.
    pub fn begin_step_with(
        &mut self,
        k: u32,
        extra: &[LinkMessage],
        silent: bool,
    ) -> (&[Datagram], Option<Frame>) {
        let t = f64::from(k) * self.dt;
        self.t = t;
        self.sim.advance(t);
        self.truth.push(self.sim.row(k));
        if !self.keep_truth && self.truth.len() > 1 {
            self.truth.remove(0);
        }
        self.msgs.clear();
        self.sim.due_into(t, &mut self.msgs);
        self.msgs.extend_from_slice(extra);
        if silent {
            self.msgs.clear();
        }
        let to = self.recipient;
        self.dgs.clear();
        for m in &self.msgs {
            if let Some(d) = self.link.encode_to(to, m) {
                self.dgs.push(d);
            }
        }
        self.sent = self.sent.wrapping_add(self.dgs.len() as u16);
        self.awaiting = Some(k);
        let tick = Sync::Tick {
            step: k,
            datagrams: self.sent,
        }
        .to_frame(BENCH_ADDRESS)
        .ok();
        (&self.dgs, tick)
    }

    /// Realtime (no bench clock): the datagrams due at `t`, s on the scenario's clock, addressed
    /// as [`Self::begin_step`]'s are; replies are then taken at `t` ([`Self::on_reply`]).
    pub fn due_datagrams(&mut self, t: f64) -> &[Datagram] {
        self.t = t;
        self.sim.advance(t);
        self.msgs.clear();
        self.sim.due_into(t, &mut self.msgs);
        let to = self.recipient;
        self.dgs.clear();
        for m in &self.msgs {
            if let Some(d) = self.link.encode_to(to, m) {
                self.dgs.push(d);
            }
        }
        &self.dgs
    }

    /// A frame from the bus; true when it completes the step being awaited.
    pub fn on_frame(&mut self, f: &Frame) -> bool {
        match Sync::from_frame(f) {
            Some(Sync::GatewayDone { step, .. }) => self.on_gateway_done(step),
            _ => false,
        }
    }

    /// The step being awaited and the datagrams sent so far: what the tick frame of
    /// [`Self::begin_step`] carries (for an in-process run that passes the sync as events).
    pub fn awaited_tick(&self) -> Option<(u32, u16)> {
        self.awaiting.map(|k| (k, self.sent))
    }

    /// The gateway finished `step` (a `GatewayDone` frame or an in-process event); true when
    /// it completes the step being awaited.
    pub fn on_gateway_done(&mut self, step: u32) -> bool {
        if self.awaiting == Some(step) {
            self.awaiting = None;
            true
        } else {
            false
        }
    }

    /// A reply datagram from the slave (checked by the master, see [`MasterSim::on_reply`]).
    pub fn on_reply(&mut self, bytes: &[u8]) {
        self.replies += 1;
        let t = self.t;
        self.sim.on_reply(bytes, t);
    }

    /// Keep only the current step's truth row (a long run's memory stays constant; the
    /// caller streams [`Self::truth`] to disk each step).
    pub fn set_keep_truth(&mut self, keep: bool) {
        self.keep_truth = keep;
    }

    /// Replies received.
    pub fn replies(&self) -> u64 {
        self.replies
    }

    /// The End frame.
    pub fn end_frame(&self, k: u32) -> Option<Frame> {
        Sync::End(k).to_frame(BENCH_ADDRESS).ok()
    }

    /// The truth log.
    pub fn truth(&self) -> &[MasterRow] {
        &self.truth
    }
}

/// The master truth as CSV.
pub fn master_csv(rows: &[MasterRow]) -> String {
    let mut s = String::from("step,t,x,y,heading,speed\n");
    for r in rows {
        s.push_str(&format!(
            "{},{:?},{:?},{:?},{:?},{:?}\n",
            r.step, r.t, r.x, r.y, r.heading, r.speed
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node() -> MasterNode {
        let sc = Scenario::load("follow").unwrap();
        let ltp = LocalTangentPlane::new(45.0, 7.0, 0.0).unwrap();
        MasterNode::new(MasterSim::new(&sc, ltp), MasterLink::Plain, sc.dt_s)
    }

    #[test]
    fn begin_step_with_nothing_extra_is_begin_step() {
        let (mut a, mut b) = (node(), node());
        for k in 0..300 {
            assert_eq!(a.begin_step(k), b.begin_step_with(k, &[], false));
        }
        assert_eq!(a.truth(), b.truth());
    }

    #[test]
    fn extra_messages_are_counted_and_silence_sends_nothing() {
        let mut n = node();
        // The first status (t = 0) arrives after the 0.1 s link delay.
        let (d0, t0) = n.begin_step(0);
        assert!(d0.is_empty());
        assert_eq!(
            Sync::from_frame(&t0.unwrap()),
            Some(Sync::Tick {
                step: 0,
                datagrams: 0
            })
        );
        let stop = n.sim.stop(0.01);
        let (d1, t1) = n.begin_step_with(1, &[stop], false);
        assert_eq!(d1.len(), 1);
        assert!(d1[0].starts_with("CS"), "{}", d1[0]);
        assert_eq!(
            Sync::from_frame(&t1.unwrap()),
            Some(Sync::Tick {
                step: 1,
                datagrams: 1
            })
        );
        // At 0.1 s the status is due: silent sends none and the count stays.
        let (d2, t2) = n.begin_step_with(10, &[], true);
        assert!(d2.is_empty());
        assert_eq!(
            Sync::from_frame(&t2.unwrap()),
            Some(Sync::Tick {
                step: 10,
                datagrams: 1
            })
        );
        // Speaking again at 0.6 s: only the status of 0.5 s goes out.
        let (d3, t3) = n.begin_step(60);
        assert_eq!(d3.len(), 1);
        assert!(d3[0].starts_with('M'), "{}", d3[0]);
        assert_eq!(
            Sync::from_frame(&t3.unwrap()),
            Some(Sync::Tick {
                step: 60,
                datagrams: 2
            })
        );
        assert_eq!(n.truth().len(), 4);
    }

    #[test]
    fn the_second_command_goes_out_at_its_time_addressed_as_the_first_and_is_reissued() {
        use crate::scenario::Leave;
        use gateway::link::Addressed;
        let mut sc = Scenario::load("follow").unwrap();
        sc.command_sent_at_s = Some(5.0);
        sc.leave = Some(Leave {
            at_s: 20.0,
            command: Command::Goto {
                x: 10.0,
                y: 0.0,
                heading_deg: 90.0,
            },
        });
        let ltp = LocalTangentPlane::new(45.0, 7.0, 0.0).unwrap();
        let to = NodeId::new("slave2").unwrap();
        let mut n = MasterNode::new(MasterSim::new(&sc, ltp), MasterLink::Plain, sc.dt_s);
        n.set_recipient(Some(to));
        n.sim.accept_plain_replies();
        // Every CF and CG delivered up to 25 s: (step, recipient, header), after the link
        // delay (the situation requests R are addressed too).
        let mut commands = Vec::new();
        for k in 0..2500 {
            let (dgs, _) = n.begin_step(k);
            for d in dgs {
                let a = Addressed::parse(d.as_bytes()).unwrap();
                if matches!(a.message.header(), "CF" | "CG") {
                    commands.push((k, a.to, a.message.header()));
                }
            }
        }
        assert_eq!(
            commands,
            [(510, Some(to), "CF"), (2010, Some(to), "CG")],
            "the first at 5 s (not the master's start, 1 s), the second at 20 s"
        );
        assert_eq!(n.sim.command_in_force(), sc.final_command());
        // A stop status the master did not ask for: the command in force goes out again.
        let ss = LinkMessage::StopStatus { t: 25.0 }.format().unwrap();
        assert!(n.sim.on_reply(ss.as_bytes(), 25.0));
        assert_eq!(n.sim.reissued(), 1);
        let (dgs, _) = n.begin_step(2510);
        let again: Vec<_> = dgs
            .iter()
            .map(|d| Addressed::parse(d.as_bytes()).unwrap())
            .filter(|a| matches!(a.message.header(), "CF" | "CG"))
            .map(|a| (a.to, a.message.header()))
            .collect();
        assert_eq!(again, [(Some(to), "CG")]);
    }
}
