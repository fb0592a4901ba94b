//! Every default of an optional mission field, in one place: `parse.rs` reads them and
//! `example.toml` (printed by `shoal --example`) writes them out, which a test checks.

use super::schema::{
    ChannelKind, Frame, Law, MacKind, NavKind, NavigationConfig, PredictorKind, SafetyAction,
    Turns, VehicleModel,
};

pub const SEED: u64 = 1;
pub const DT_S: f64 = 0.05;
/// No water current (m/s east, m/s north).
pub const CURRENT: (f64, f64) = (0.0, 0.0);
/// A uniform current: no gradient (m/s per km).
pub const CURRENT_GRADIENT: [[f64; 2]; 2] = [[0.0; 2]; 2];
pub const CONTROL_PERIOD_S: f64 = 0.1;
/// `[sim] model_mismatch`: real vehicles differ from their nominal model by 10 % and
/// more (the paper's configs, and those of README's earlier sections, name 0).
pub const MODEL_MISMATCH: f64 = 0.1;
/// Its upper bound: a vehicle off its model by half is another vehicle.
pub const MODEL_MISMATCH_LIMIT: f64 = 0.5;
pub const SETTLE_S: f64 = 60.0;
/// The paper's UWM2000 exchange period.
pub const PERIOD_S: f64 = 20.0;
pub const CHANNEL_KIND: ChannelKind = ChannelKind::Acoustic;
/// Fresh water at 15 °C; the default sound speed comes from it (Marczak).
pub const WATER_TEMP_C: f64 = 15.0;
pub const MODEM_DELAY_S: f64 = 0.0;
pub const RANGE_M: f64 = 1200.0;
/// The true sound speed off the mission's by 3 m/s (about 1 °C of water temperature,
/// Marczak), and the true modem delay off by 1 ms: what a bench calibration leaves.
pub const SOUND_SPEED_ERROR_MPS: f64 = 3.0;
pub const MODEM_DELAY_ERROR_S: f64 = 0.001;
pub const RANGING_ENABLED: bool = true;
/// The UWM2000 reports no arrival time, so the gateway times the frame's first byte on
/// the serial line: 5 ms (a modem with hardware time stamps: 0.1-0.3 ms).
pub const RANGING_JITTER_SD_S: f64 = 0.005;
/// Multipath: 5 % of ranges too long, by up to [`OUTLIER_MAX_M`].
pub const RANGING_OUTLIER_RATE: f64 = 0.05;
pub const OUTLIER_MAX_M: f64 = 50.0;
/// GPS PPS before the dive: 1 ms; a TCXO drifts about 1 ppm (a chip-scale atomic clock
/// about 0.001, a free-running crystal 20-50).
pub const CLOCK_OFFSET_SD_S: f64 = 0.001;
pub const CLOCK_DRIFT_SD_PPM: f64 = 1.0;
/// The paper's measured ~3 % loss, in bursts.
pub const LOSS_RATE: f64 = 0.03;
pub const MEAN_BURST: f64 = 3.0;
pub const ARRIVAL_RADIUS_M: f64 = 5.0;
pub const START_SPEED_MPS: f64 = 0.0;
/// shoal's own law for a mission that names none (the paper configs name `paper`).
pub const LAW: Law = Law::Shoal;
pub const LOOKAHEAD_M: f64 = 10.0;
/// The paper's `chi = (3 / pi) atan(.)`.
pub const SPEED_GAIN: f64 = 3.0 / std::f64::consts::PI;
pub const KC: f64 = 15.0;
pub const KA: f64 = 5.0;
/// The `shoal` law: a 12 s time constant on the position error, a slow integral for
/// what the current estimate leaves, the correction at most 1 m/s.
pub const SHOAL_KP: f64 = 0.08;
pub const SHOAL_KI: f64 = 0.001;
pub const SHOAL_MAX_CORRECTION_MPS: f64 = 1.0;
/// shoal's turns (smooth, gentle enough for every slot), for missions that name none.
pub const TURNS: Turns = Turns::Formation;
/// shoal's frame: the planned path's tangent, which does not leap at a waypoint.
pub const FRAME: Frame = Frame::Path;
/// shoal's predictor: the mission estimator, fed by every state heard.
pub const PREDICTOR: PredictorKind = PredictorKind::Mission;
pub const LEADER_TIMEOUT_S: f64 = 120.0;
/// The UWM2000's payload rate (Table I of the paper).
pub const BIT_RATE_BPS: f64 = 6600.0;
/// Acquisition preamble before every frame (an assumption; LinkQuest does not publish it).
pub const PREAMBLE_S: f64 = 0.1;
pub const BIT_ERROR_RATE: f64 = 0.0;
pub const MAC: MacKind = MacKind::Tdma;
pub const GUARD_S: f64 = 0.5;
/// Frames whose time of fix is older than this are replays.
pub const MAX_AGE_S: f64 = 60.0;
/// Frames stamped further than this in the future are replays (clock skew allowance).
pub const CLOCK_SKEW_S: f64 = 1.0;
/// Upper bounds of the timing fields, checked by the parser: beyond them a state from
/// the distant past or future would be taken, or a lost leader never noticed. An hour
/// is far above any exchange period; a minute of clock skew means the clocks are wrong.
pub const MAX_AGE_LIMIT_S: f64 = 3600.0;
pub const CLOCK_SKEW_LIMIT_S: f64 = 60.0;
pub const LEADER_TIMEOUT_LIMIT_S: f64 = 3600.0;
// Vehicle model (frontseat) defaults.
pub const NOMOTO_T_S: f64 = 1.0;
pub const NOMOTO_K_PER_S: f64 = 0.25;
pub const RUDDER_MAX_DEG: f64 = 20.0;
pub const SURGE_TAU_S: f64 = 5.0;
pub const SPEED_MAX_MPS: f64 = 2.5;
pub const HEADING_KP: f64 = 2.0;
pub const HEADING_KI: f64 = 0.02;
pub const HEADING_KD: f64 = 1.0;
/// Depth: a small AUV rated to 100 m (Iver3, EcoMapper), diving or rising at most
/// 0.5 m/s, its depth loop settling in about three times 5 s.
pub const MAX_DEPTH_M: f64 = 100.0;
pub const DEPTH_TAU_S: f64 = 5.0;
pub const MAX_VERTICAL_SPEED_MPS: f64 = 0.5;
/// A leader at the surface; a follower's slot at its leader's depth.
pub const DEPTH_M: f64 = 0.0;
pub const OFFSET_Z_M: f64 = 0.0;

/// The default sound speed: fresh water (m/s) at temperature `t_c` (°C), Marczak (1997).
pub fn marczak_sound_speed(t_c: f64) -> f64 {
    1.402385e3 + 5.038813 * t_c - 5.799136e-2 * t_c.powi(2) + 3.287156e-4 * t_c.powi(3)
        - 1.398845e-6 * t_c.powi(4)
        + 2.787860e-9 * t_c.powi(5)
}

impl Default for VehicleModel {
    fn default() -> Self {
        Self {
            nomoto_t_s: NOMOTO_T_S,
            nomoto_k_per_s: NOMOTO_K_PER_S,
            rudder_max_deg: RUDDER_MAX_DEG,
            surge_tau_s: SURGE_TAU_S,
            speed_max_mps: SPEED_MAX_MPS,
            heading_kp: HEADING_KP,
            heading_ki: HEADING_KI,
            heading_kd: HEADING_KD,
            max_depth_m: MAX_DEPTH_M,
            depth_tau_s: DEPTH_TAU_S,
            max_vertical_speed_mps: MAX_VERTICAL_SPEED_MPS,
        }
    }
}

/// `[safety]`: no two vehicles closer than this (m); the agents keep it.
pub const MIN_SEPARATION_M: f64 = 10.0;
/// `[safety]`: mission seconds a `track` setpoint stays valid.
pub const SETPOINT_TTL_S: f64 = 5.0;
/// `[safety]`: what a lost follower does.
pub const ON_LOST: SafetyAction = SafetyAction::Hold;
/// `[safety]`: what every vehicle does at mission end and on abort.
pub const ON_END: SafetyAction = SafetyAction::Hold;

/// `[navigation]`: what a simulated vehicle's navigation gets wrong: a compass and a
/// speed log, what a small AUV under water has (the paper's configs, and those of
/// README's earlier sections, name `perfect`).
pub const NAV_KIND: NavKind = NavKind::Compass;
/// A GPS fix at the surface before the dive (a consumer receiver's 2 m, 1 sigma).
pub const START_FIX_SD_M: f64 = 2.0;
/// A fluxgate compass after calibration in a small AUV: a bias of about 2 degrees
/// (1 sigma), drifting by 0.5 degrees over minutes, 0.3 degrees of noise.
pub const HEADING_BIAS_SD_DEG: f64 = 2.0;
pub const HEADING_DRIFT_SD_DEG: f64 = 0.5;
pub const HEADING_DRIFT_TAU_S: f64 = 300.0;
pub const HEADING_NOISE_SD_DEG: f64 = 0.3;
/// A propeller-turns or paddle-wheel speed log: 5 % scale error, 0.05 m/s noise.
pub const SPEED_SCALE_SD: f64 = 0.05;
pub const SPEED_NOISE_SD_MPS: f64 = 0.05;
/// The current a compass navigation (gps between fixes) assumes it may not see: a
/// lake's 0.05 m/s.
pub const CURRENT_SD_MPS: f64 = 0.05;
/// A small DVL (Teledyne Pathfinder / Nortek DVL500 class): 0.4 cm/s noise, 1 % scale.
pub const DVL_NOISE_SD_MPS: f64 = 0.004;
pub const DVL_SCALE_SD: f64 = 0.01;
/// A consumer GPS: 2 m error correlated over a minute, a fix a second.
pub const GPS_SD_M: f64 = 2.0;
pub const GPS_TAU_S: f64 = 60.0;
pub const GPS_PERIOD_S: f64 = 1.0;

impl Default for NavigationConfig {
    fn default() -> Self {
        Self {
            kind: NAV_KIND,
            start_fix_sd_m: START_FIX_SD_M,
            heading_bias_sd_deg: HEADING_BIAS_SD_DEG,
            heading_drift_sd_deg: HEADING_DRIFT_SD_DEG,
            heading_drift_tau_s: HEADING_DRIFT_TAU_S,
            heading_noise_sd_deg: HEADING_NOISE_SD_DEG,
            speed_scale_sd: SPEED_SCALE_SD,
            speed_noise_sd_mps: SPEED_NOISE_SD_MPS,
            current_sd_mps: CURRENT_SD_MPS,
            dvl_noise_sd_mps: DVL_NOISE_SD_MPS,
            dvl_scale_sd: DVL_SCALE_SD,
            gps_sd_m: GPS_SD_M,
            gps_tau_s: GPS_TAU_S,
            gps_period_s: GPS_PERIOD_S,
        }
    }
}
