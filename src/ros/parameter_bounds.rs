//! Every numeric node parameter's range, in one table: `NodeConfig::validate` (config.rs), the live
//! parameters (live_parameters.rs) and `ros2 param describe` (parameter_descriptors.rs) all read it, so
//! what the node accepts and what it says it accepts cannot drift apart.

/// The numeric range of one parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    pub name: &'static str,
    pub lo: f64,
    pub hi: f64,
    /// The bound itself is excluded ("a positive number": lo 0, open).
    pub lo_open: bool,
    pub hi_open: bool,
    pub integer: bool,
    /// How the error message and `describe` state it.
    pub allowed: &'static str,
}

const MAX: f64 = f64::MAX;

const fn closed(name: &'static str, lo: f64, hi: f64, allowed: &'static str) -> Bound {
    Bound { name, lo, hi, lo_open: false, hi_open: false, integer: false, allowed }
}

const fn positive(name: &'static str) -> Bound {
    Bound { name, lo: 0.0, hi: MAX, lo_open: true, hi_open: false, integer: false, allowed: "must be a positive number" }
}

const fn integer(name: &'static str, lo: f64, hi: f64, allowed: &'static str) -> Bound {
    Bound { name, lo, hi, lo_open: false, hi_open: false, integer: true, allowed }
}

/// Every numeric node parameter's range.
pub const BOUNDS: &[Bound] = &[
    closed("control_rate_hz", 1.0, 1000.0, "must be in 1..=1000"),
    closed("robot_description_wait_s", 0.0, 600.0, "must be in 0..=600 s (0: the topic is not read)"),
    positive("status_rate_hz"),
    positive("diagnostics_rate_hz"),
    closed("max_obs_age_ms", 1.0, 60_000.0, "must be in 1..=60000 ms"),
    positive("max_camera_joint_skew_ms"),
    integer("inference_steps", 1.0, 1000.0, "must be in 1..=1000"),
    closed("replan_margin_ms", 0.0, 10_000.0, "must be in 0..=10000 ms"),
    closed("fresh_frame_lookahead_ms", 0.0, 10_000.0, "must be in 0..=10000 ms (0: plan exactly when due)"),
    closed("inference_delay_ms", 0.0, 10_000.0, "must be in 0..=10000 (0 in normal use)"),
    integer("max_instruction_bytes", 1.0, MAX, "must be >= 1"),
    positive("max_future_stamp_ms"),
    integer("max_image_pixels", 1.0, MAX, "must be >= 1"),
    positive("window_grace_ms"),
    closed("start_pose_tolerance_rad", 0.0, 0.1, "must be in 0..=0.1 rad"),
    positive("tracking.max_error_rad"),
    positive("tracking.max_duration_ms"),
    closed("tracking.lag_ms", 0.0, MAX, "must be a number >= 0"),
    closed("workspace.keep_out_margin_m", -1.0, 1.0, "must be in -1..=1 m"),
    closed("workspace.min_flange_radius_m", 0.0, 2.0, "must be in 0..=2 m (0: no column check)"),
    positive("exit_brake_timeout_s"),
    closed("dds_liveness_timeout_s", 0.0, MAX, "must be >= 0 (0 disables the check)"),
    closed("min_instruction_similarity", -1.0, 1.0, "must be a cosine similarity in -1..=1 (-1 accepts every instruction)"),
    positive("warn_interval_s"),
    integer("inference_threads", 1.0, 1024.0, "must be in 1..=1024"),
    integer("realtime_priority", 0.0, 99.0, "must be in 0..=99"),
    positive("scheduler.tracking_bandwidth_hz"),
    integer("scheduler.max_chunks", 1.0, 64.0, "must be in 1..=64"),
    closed("scheduler.blend.window_s", 0.0, 10.0, "must be in 0..=10 s"),
    closed("scheduler.blend.overlap_s", 0.0, 10.0, "must be in 0..=10 s"),
    closed("scheduler.blend.decay", 0.0, 100.0, "must be in 0..=100"),
    Bound {
        name: "completion.threshold",
        lo: 0.0,
        hi: 1.0,
        lo_open: true,
        hi_open: true,
        integer: false,
        allowed: "must be a probability strictly between 0 and 1",
    },
    integer("completion.confirmations", 1.0, 100.0, "must be in 1..=100 planning decisions"),
    closed("completion.unasked_hold_s", 0.0, 60.0, "must be in 0..=60 s"),
    closed("ready_pose.tolerance_rad", 0.001, 1.0, "must be in 0.001..=1 rad"),
    closed("ready_pose.timeout_s", 0.1, 60.0, "must be in 0.1..=60 s"),
    closed("ready_pose.speed_rad_s", 0.01, 2.0, "must be in 0.01..=2 rad/s (the arm's limits still apply)"),
    closed("ready_pose.settle_s", 0.0, 10.0, "must be in 0..=10 s"),
    closed("ready_pose.retry_after_s", 0.0, 3600.0, "must be in 0..=3600 s (0: a stuck step is never tried again)"),
    integer("ready_pose.max_retries", 0.0, 100.0, "must be in 0..=100"),
];

impl Bound {
    pub fn admits(&self, v: f64) -> bool {
        let above = if self.lo_open { v > self.lo } else { v >= self.lo };
        let below = if self.hi_open { v < self.hi } else { v <= self.hi };
        v.is_finite() && above && below && (!self.integer || v.fract() == 0.0)
    }
}

pub fn bound(name: &str) -> Option<&'static Bound> {
    BOUNDS.iter().find(|b| b.name == name)
}
