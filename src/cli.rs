//! Command-line interface: argument parsing and the thin glue from commands to the library.

use clap::{Args, Parser, Subcommand, ValueEnum};
use nalgebra::Vector3;
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

use crate::control::bws::BwsControllerKind;
use crate::control::limb3::Limb3ControllerConfig;
use crate::control::trajectory::Limb3Trajectory;
use crate::device::sim::bws::BwsSimConfig;
use crate::device::sim::disturbance::DisturbanceSpec;
use crate::model::limb3::{Limb3, Limb3Params};
use crate::scenario::bws::{run_bws, BwsSample, BwsScenario};
use crate::scenario::experiments;
use crate::scenario::files::{self, FileError};
use crate::scenario::limb3::{
    record_reference, run_limb3, Limb3Sample, Limb3Scenario, ScenarioError,
};

#[derive(Debug, Parser)]
#[command(
    name = "rehab-console",
    version,
    about = "Rehabilitation robot console: models, controllers and simulators of the two seed devices"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    #[cfg(feature = "server")]
    /// The therapist console and REST API, with the engine on the chosen device profile.
    Serve(crate::server::ServeArgs),
    /// Rigid-body dynamics of the default limb at one state, as JSON.
    Dynamics(DynamicsArgs),
    /// Closed-loop simulation of one device, as CSV samples or a JSON summary.
    #[command(subcommand)]
    Simulate(SimulateCommand),
    /// Runs the seeds' experiments and prints the comparison tables (Markdown).
    Experiments(ExperimentsArgs),
    /// Real-time benchmarks.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// A board emulator on a pseudo-terminal, running the simulated limb behind the board
    /// protocol (docs/protocol.md). Type a fault on stdin to inject it: corrupt, drop N,
    /// swap, silent, disconnect, restart.
    EmulateBoard(EmulateBoardArgs),
}

#[derive(Debug, Args)]
pub struct EmulateBoardArgs {
    /// Where to put the board's serial port (a symlink to the pseudo-terminal).
    #[arg(long)]
    pub port: PathBuf,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long, value_parser = parse_duration)]
    pub seconds: Option<f64>,
    /// Which board: the limb's (`limb3`) or the BWS unit's servo interface (`bws`).
    #[arg(long, default_value = "limb3", value_parser = ["limb3", "bws"])]
    pub device: String,
    /// BWS only: the patient's load on the harness, N (`F` of eq. 1).
    #[arg(long, default_value_t = 0.0, value_parser = parse_load)]
    pub load_n: f64,
}

fn parse_load(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=750.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a load between 0 and 750 N")),
    }
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// The 1 kHz loop in real time, idle and with the other core loaded.
    Engine(BenchEngineArgs),
    #[cfg(feature = "server")]
    /// The recorder's sustained ingest and the review queries on a long session.
    Store(BenchStoreArgs),
    #[cfg(feature = "server")]
    /// Live WebSocket clients on loopback against a running server: latency, losses, and
    /// the engine's timing with and without them.
    Ws(BenchWsArgs),
}

#[derive(Debug, Args)]
#[cfg(feature = "server")]
pub struct BenchWsArgs {
    #[arg(long, default_value_t = 20)]
    pub clients: usize,
    /// Seconds per run (two runs: without and with clients).
    #[arg(long, default_value_t = 10.0, value_parser = parse_duration)]
    pub seconds: f64,
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
#[cfg(feature = "server")]
pub struct BenchStoreArgs {
    /// Length of the synthetic 1 kHz limb session, seconds.
    #[arg(long, default_value_t = 600.0, value_parser = parse_duration)]
    pub seconds: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct BenchEngineArgs {
    /// Seconds per run (two runs).
    #[arg(long, default_value_t = 10.0, value_parser = parse_duration)]
    pub seconds: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Busy-wait before each deadline, microseconds (the rest of the period is slept).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(0..=1000))]
    pub spin_us: u64,
}

#[derive(Debug, Args)]
pub struct DynamicsArgs {
    /// Joint angles hip,knee,ankle (rad).
    #[arg(long, value_parser = parse_triplet, allow_hyphen_values = true)]
    pub q: [f64; 3],
    /// Joint speeds (rad/s).
    #[arg(long, value_parser = parse_triplet, allow_hyphen_values = true)]
    pub qd: [f64; 3],
    /// Joint accelerations (rad/s^2).
    #[arg(long, value_parser = parse_triplet, allow_hyphen_values = true)]
    pub qdd: [f64; 3],
}

#[derive(Debug, Subcommand)]
pub enum SimulateCommand {
    /// The body-weight-support unit (variants 1-3 of the seed).
    Bws(SimulateBwsArgs),
    /// The 3-DOF limb robot replaying a trajectory.
    Limb3(SimulateLimb3Args),
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum BwsControllerArg {
    /// PD plus dynamics compensation (eq. 8).
    Pdc,
    /// Plain PD (the PD part alone).
    Pd,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PlantArg {
    /// The plant is exactly the controller's model (the seed's simulation).
    Nominal,
    /// The documented mismatch with sensor noise.
    Mismatched,
}

#[derive(Debug, Args)]
pub struct OutputArgs {
    /// Write CSV here instead of standard output.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object of metrics instead of samples.
    #[arg(long)]
    pub summary: bool,
    /// Simulated time in seconds [default: 3 for bws; for limb3 12 with a named trajectory,
    /// the table's length with a file].
    #[arg(long, value_parser = parse_duration)]
    pub duration: Option<f64>,
}

#[derive(Debug, Args)]
pub struct SimulateBwsArgs {
    /// 1: eq. 20, F = 0; 2: eq. 20, F = 300 N; 3: eq. 21, F = 300 N.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=3))]
    pub variant: u8,
    #[arg(long, value_enum, default_value_t = BwsControllerArg::Pdc)]
    pub controller: BwsControllerArg,
    #[command(flatten)]
    pub output: OutputArgs,
    /// Control-law rate in Hz (the seed's gains need >= 20 kHz).
    #[arg(long, default_value_t = 20_000.0, value_parser = parse_rate)]
    pub rate: f64,
    /// Rate of the CSV rows in Hz (the law runs at --rate either way).
    #[arg(long, default_value_t = 1000.0, value_parser = parse_rate)]
    pub sample_rate: f64,
    #[arg(long, value_enum, default_value_t = PlantArg::Nominal)]
    pub plant: PlantArg,
    /// Append the sliding variables s_a, s_p and L' to each CSV row.
    #[arg(long)]
    pub extended: bool,
}

#[derive(Debug, Args)]
pub struct SimulateLimb3Args {
    /// PFFC (eqs. 10-14), pure PID, or gravity-compensated PD (eq. 5).
    #[arg(long, value_parser = ["pffc", "pid", "pdg"])]
    pub controller: String,
    /// A named trajectory (gait, hip-sine, sine) or a CSV (t,hip,knee,ankle) / JSON file.
    #[arg(long)]
    pub trajectory: String,
    #[arg(long, default_value = "none", value_parser = ["none", "100g", "200g", "500g", "push"])]
    pub load: String,
    /// Link whose cuff carries the load.
    #[arg(long, default_value = "thigh", value_parser = ["thigh", "shank", "foot"])]
    pub load_link: String,
    #[command(flatten)]
    pub output: OutputArgs,
    /// Save this run's torques as the reference for later runs (the seed's Set 2).
    #[arg(long)]
    pub save_reference: Option<PathBuf>,
    /// Reference torques from an unloaded run: tau_R for PFFC, and the torque-error metric.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Seed of the simulated sensors' noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct ExperimentsArgs {
    /// Also write the tables to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Error)]
pub enum CliError {
    #[cfg(feature = "server")]
    #[error(transparent)]
    Serve(#[from] crate::server::ServeError),
    #[cfg(feature = "server")]
    #[error(transparent)]
    StoreBench(#[from] crate::store::bench::StoreBenchError),
    #[cfg(feature = "server")]
    #[error(transparent)]
    WsBench(#[from] crate::telemetry::bench::WsBenchError),
    #[error(transparent)]
    File(#[from] FileError),
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("writing output: {0}")]
    Io(#[from] std::io::Error),
    #[error("writing CSV: {0}")]
    Csv(#[from] csv::Error),
    #[error("encoding JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("--trajectory {0:?} is neither a named trajectory ({names}) nor an existing file", names = Limb3Trajectory::NAMES.join(", "))]
    UnknownTrajectory(String),
    #[error("the inertia matrix is not positive definite at this state")]
    Singular,
    #[error("--save-reference and --reference together would overwrite the reference being used")]
    ReferenceConflict,
    #[error(transparent)]
    Bench(#[from] crate::engine::bench::BenchError),
    #[error("pseudo-terminal: {0}")]
    Pty(#[from] serialport::Error),
    #[error(
        "{path} exists and is not a link this command made; remove it or choose another --port"
    )]
    PortExists { path: String },
    #[error(transparent)]
    Sim(#[from] crate::device::sim::limb3::SimError),
}

pub fn parse_triplet(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "expected three comma-separated numbers (hip,knee,ankle), got {} in {s:?}",
            parts.len()
        ));
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        let v: f64 = p.parse().map_err(|_| format!("{p:?} is not a number"))?;
        if !v.is_finite() {
            return Err(format!("{p:?} is not a finite number"));
        }
        *o = v;
    }
    Ok(out)
}

fn parse_positive(s: &str, max: f64, what: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if !(v.is_finite() && v > 0.0 && v <= max) {
        return Err(format!("{what} must be in (0, {max}], got {s}"));
    }
    Ok(v)
}

fn parse_duration(s: &str) -> Result<f64, String> {
    parse_positive(s, 3600.0, "duration in seconds")
}

fn parse_rate(s: &str) -> Result<f64, String> {
    parse_positive(s, 1.0e6, "rate in Hz")
}

fn link_index(name: &str) -> usize {
    ["thigh", "shank", "foot"]
        .iter()
        .position(|l| *l == name)
        .unwrap_or(0)
}

pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Dynamics(args) => dynamics(&args),
        Command::Simulate(SimulateCommand::Bws(args)) => simulate_bws(&args),
        Command::Simulate(SimulateCommand::Limb3(args)) => simulate_limb3(&args),
        Command::Bench(BenchCommand::Engine(args)) => bench_engine(&args),
        #[cfg(feature = "server")]
        Command::Bench(BenchCommand::Store(args)) => bench_store(&args),
        #[cfg(feature = "server")]
        Command::Bench(BenchCommand::Ws(args)) => bench_ws(&args),
        Command::EmulateBoard(args) => emulate_board(&args),
        #[cfg(feature = "server")]
        Command::Serve(args) => Ok(crate::server::serve(args)?),
        Command::Experiments(args) => {
            let report = experiments::run_all(&mut std::io::stderr())?;
            print!("{report}");
            if let Some(path) = args.out {
                std::fs::write(&path, &report)?;
            }
            Ok(())
        }
    }
}

fn dynamics(args: &DynamicsArgs) -> Result<(), CliError> {
    let model = Limb3::new(Limb3Params::default());
    let (q, qd, qdd) = (
        Vector3::from(args.q),
        Vector3::from(args.qd),
        Vector3::from(args.qdd),
    );
    let m = model.mass_matrix(&q);
    if m.cholesky().is_none() {
        return Err(CliError::Singular);
    }
    let rows: Vec<[f64; 3]> = (0..3).map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]]).collect();
    let coriolis: [f64; 3] = model.coriolis(&q, &qd).into();
    let gravity: [f64; 3] = model.gravity(&q).into();
    let tau: [f64; 3] = model.inverse_dynamics(&q, &qd, &qdd).into();
    let out = json!({"M": rows, "coriolis": coriolis, "gravity": gravity, "tau": tau});
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}

fn csv_sink(out: &Option<PathBuf>) -> Result<csv::Writer<Box<dyn Write>>, CliError> {
    let sink: Box<dyn Write> = match out {
        Some(path) => Box::new(std::io::BufWriter::new(std::fs::File::create(path)?)),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    Ok(csv::Writer::from_writer(sink))
}

fn simulate_bws(args: &SimulateBwsArgs) -> Result<(), CliError> {
    let kind = match args.controller {
        BwsControllerArg::Pdc => BwsControllerKind::PdCompensated,
        BwsControllerArg::Pd => BwsControllerKind::Pd,
    };
    // The variant range is enforced by clap; 1 is only the type's fallback.
    let mut scenario = BwsScenario::variant(args.variant, kind).unwrap_or_else(|| {
        BwsScenario::variant(1, kind).unwrap_or_else(|| unreachable!("variant 1 exists"))
    });
    scenario.duration_s = args.output.duration.unwrap_or(3.0);
    scenario.control_rate_hz = args.rate;
    if let PlantArg::Mismatched = args.plant {
        scenario.sim = BwsSimConfig::mismatched();
    }
    if args.output.summary {
        let summary = run_bws(&scenario, usize::MAX, |_| {});
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    let decimation = (args.rate / args.sample_rate).round().max(1.0) as usize;
    let mut w = csv_sink(&args.output.out)?;
    let mut header = BwsSample::CSV_HEADER.to_vec();
    if args.extended {
        header.extend(BwsSample::EXTENDED_HEADER);
    }
    w.write_record(header)?;
    let mut failure = None;
    let mut row = Vec::with_capacity(15);
    run_bws(&scenario, decimation, |s| {
        row.clear();
        row.extend(s.csv_record());
        if args.extended {
            row.extend(s.extended_record());
        }
        if failure.is_none() {
            failure = files::write_number_row(&mut w, &row).err();
        }
    });
    if let Some(e) = failure {
        return Err(e.into());
    }
    w.flush()?;
    Ok(())
}

/// Default length of a run on a named trajectory: three cycles of the 4 s gait.
const NAMED_TRAJECTORY_S: f64 = 12.0;

fn limb3_trajectory(spec: &str, duration_s: f64) -> Result<Limb3Trajectory, CliError> {
    if let Some(t) = Limb3Trajectory::named(spec, duration_s) {
        return Ok(t);
    }
    let path = Path::new(spec);
    if !path.exists() {
        return Err(CliError::UnknownTrajectory(spec.to_string()));
    }
    Ok(files::read_trajectory(path)?)
}

fn simulate_limb3(args: &SimulateLimb3Args) -> Result<(), CliError> {
    if args.save_reference.is_some() && args.save_reference == args.reference {
        return Err(CliError::ReferenceConflict);
    }
    let controller = Limb3ControllerConfig::from_name(&args.controller)
        .unwrap_or(Limb3ControllerConfig::Pffc(Default::default()));
    let trajectory = limb3_trajectory(
        &args.trajectory,
        args.output.duration.unwrap_or(NAMED_TRAJECTORY_S),
    )?;
    let duration_s = args
        .output
        .duration
        .unwrap_or_else(|| trajectory.duration_s());
    let mut scenario = Limb3Scenario::new(controller, trajectory, duration_s);
    scenario.sim.seed = args.seed;
    scenario.sim.disturbances =
        DisturbanceSpec::named(&args.load, link_index(&args.load_link)).unwrap_or_default();
    if let Some(path) = &args.reference {
        scenario.reference = Some(files::read_reference(path)?);
    }

    let mut reference = crate::scenario::limb3::ReferenceTorque::default();
    let keep_reference = args.save_reference.is_some();
    let summary = if args.output.summary {
        if keep_reference {
            let (summary, r) = record_reference(&scenario)?;
            reference = r;
            summary
        } else {
            run_limb3(&scenario, |_| {})?
        }
    } else {
        let mut w = csv_sink(&args.output.out)?;
        w.write_record(Limb3Sample::csv_header())?;
        let mut failure = None;
        let summary = run_limb3(&scenario, |s| {
            if keep_reference {
                reference.push_sample(s);
            }
            if failure.is_none() {
                failure = files::write_number_row(&mut w, &s.csv_record()).err();
            }
        })?;
        if let Some(e) = failure {
            return Err(e.into());
        }
        w.flush()?;
        summary
    };
    if let Some(path) = &args.save_reference {
        files::write_reference(path, &reference)?;
    }
    if args.output.summary {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(())
}

#[cfg(feature = "server")]
fn bench_ws(args: &BenchWsArgs) -> Result<(), CliError> {
    eprintln!(
        "bench ws: two server runs of {} s, without and with {} clients...",
        args.seconds, args.clients
    );
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let r = runtime.block_on(crate::telemetry::bench::run(args.clients, args.seconds))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!(
        "{} clients x 60 frames/s x 12 channels, {} s: {} frames, {} dropped, {} ticks lost",
        r.clients, r.seconds, r.frames, r.dropped_frames, r.lost_ticks
    );
    println!(
        "pump-to-client latency: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (+ at most 2 ms tick-to-pump)",
        r.latency_p50_ms, r.latency_p99_ms, r.latency_max_ms
    );
    println!();
    println!("| engine | misses | jitter p50 | p99 | p99.9 | max | compute p99 |");
    println!("|---|---|---|---|---|---|---|");
    for (label, t) in [
        ("no clients", &r.engine_without_clients),
        ("with clients", &r.engine_with_clients),
    ] {
        println!(
            "| {label} | {} of {} | {:.1} us | {:.1} us | {:.1} us | {:.1} us | {:.1} us |",
            t.deadline_misses,
            t.ticks,
            t.jitter.p50_us,
            t.jitter.p99_us,
            t.jitter.p999_us,
            t.jitter.max_us,
            t.compute.p99_us
        );
    }
    Ok(())
}

#[cfg(feature = "server")]
fn bench_store(args: &BenchStoreArgs) -> Result<(), CliError> {
    eprintln!(
        "bench store: recording a {} s synthetic limb session, then reading it back...",
        args.seconds
    );
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let r = runtime.block_on(crate::store::bench::run(args.seconds))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!("| measure | value |");
    println!("|---|---|");
    println!(
        "| ingest of {:.0} s x {} channels at 1 kHz | {:.2} s ({:.0}x live) |",
        r.session_s, r.channels, r.ingest_s, r.ingest_times_live
    );
    println!("| database size | {:.1} MB |", r.database_mb);
    println!(
        "| review: 4 channels, whole session, 2000 min/max buckets (median of 5) | {:.1} ms |",
        r.review_decimated_ms
    );
    println!(
        "| review: 1 channel, every sample (median of 5) | {:.1} ms |",
        r.review_full_channel_ms
    );
    Ok(())
}

fn bench_engine(args: &BenchEngineArgs) -> Result<(), CliError> {
    eprintln!(
        "bench engine: two runs of {} s (idle, then loaded)...",
        args.seconds
    );
    let runs =
        crate::engine::bench::run(args.seconds, std::time::Duration::from_micros(args.spin_us))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&runs)?);
        return Ok(());
    }
    let scheduler = if runs.iter().all(|r| r.status.realtime) {
        "SCHED_FIFO"
    } else {
        "the normal scheduler (no real-time privilege)"
    };
    println!(
        "1 kHz engine on the simulated limb, PFFC replaying the gait, {} s per run, under {scheduler}",
        args.seconds
    );
    println!("| load | ticks | deadline misses | period p50 / p99 / p99.9 / max (us) | jitter p50 / p99 / p99.9 / max (us) | compute p50 / p99 / max (us) | samples dropped |");
    println!("|---|---|---|---|---|---|---|");
    for r in &runs {
        let t = &r.status.timing;
        let p = |x: &crate::engine::timing::Percentiles| {
            format!(
                "{:.0} / {:.0} / {:.0} / {:.0}",
                x.p50_us, x.p99_us, x.p999_us, x.max_us
            )
        };
        println!(
            "| {} | {} | {} | {} | {} | {:.1} / {:.1} / {:.1} | {} |",
            r.load,
            t.ticks,
            t.deadline_misses,
            p(&t.period),
            p(&t.jitter),
            t.compute.p50_us,
            t.compute.p99_us,
            t.compute.max_us,
            r.status.dropped.samples
        );
    }
    Ok(())
}

fn parse_fault(line: &str) -> Option<crate::device::emulator::BoardFault> {
    use crate::device::emulator::BoardFault;
    let mut words = line.split_whitespace();
    Some(match words.next()? {
        "corrupt" => BoardFault::CorruptNext,
        "drop" => BoardFault::DropFrames(words.next().and_then(|n| n.parse().ok()).unwrap_or(1)),
        "swap" => BoardFault::SwapNextTwo,
        "silent" => BoardFault::GoSilent,
        "disconnect" => BoardFault::Disconnect,
        "restart" => BoardFault::Restart,
        _ => return None,
    })
}

fn emulate_board(args: &EmulateBoardArgs) -> Result<(), CliError> {
    use crate::device::emulator::{BwsBoard, Limb3Board};
    use crate::device::serial::{BwsCalibration, Limb3Calibration};
    use crate::device::sim::bws::{BwsSim, BwsSimConfig};
    use crate::device::sim::limb3::{Limb3Sim, Limb3SimConfig};
    use crate::device::sim::servo::{SpeedServo, SpeedServoConfig};
    use serialport::SerialPort;
    let (master, slave) = serialport::TTYPort::pair()?;
    let slave_path = slave.name().unwrap_or_default();
    let link = &args.port;
    if let Ok(meta) = std::fs::symlink_metadata(link) {
        if !meta.file_type().is_symlink() {
            return Err(CliError::PortExists {
                path: link.display().to_string(),
            });
        }
        std::fs::remove_file(link)?;
    }
    std::os::unix::fs::symlink(&slave_path, link)?;
    let period = std::time::Duration::from_millis(1);
    let what = format!(
        "board emulator on {slave_path}, linked at {}: 1 kHz {} sensor frames",
        link.display(),
        args.device
    );
    let sent = if args.device == "bws" {
        let config = BwsSimConfig::default();
        let servo = SpeedServo::new(SpeedServoConfig::default(), config.plant.inertia_kgm2);
        let sim = BwsSim::new(config, crate::model::bws::BwsState::default());
        let board = BwsBoard::new(sim, servo, BwsCalibration::default(), args.load_n);
        eprintln!("{what} (speed-mode servo, load {} N)", args.load_n);
        serve_board(
            crate::device::emulator::spawn(Box::new(master), board, period)?,
            args.seconds,
        )?
    } else {
        let sim = Limb3Sim::new(Limb3SimConfig::default(), None, [0.0; 3], [0.0; 3])?;
        let board = Limb3Board::new(sim, Limb3Calibration::default());
        eprintln!("{what}");
        serve_board(
            crate::device::emulator::spawn(Box::new(master), board, period)?,
            args.seconds,
        )?
    };
    drop(slave);
    let _ = std::fs::remove_file(link);
    eprintln!("board emulator stopped after {sent} frames");
    Ok(())
}

/// Runs an emulated board until `seconds` pass (or forever), injecting the faults typed on
/// stdin; returns the frames it sent.
fn serve_board<P: crate::device::emulator::BoardPlant>(
    mut board: crate::device::emulator::EmulatorHandle<P>,
    seconds: Option<f64>,
) -> Result<u64, CliError> {
    eprintln!("faults on stdin: corrupt, drop N, swap, silent, disconnect, restart");
    let (mut faults_tx, mut faults_rx) = rtrb::RingBuffer::new(16);
    std::thread::Builder::new()
        .name("board-console".into())
        .spawn(move || {
            for line in std::io::stdin().lines().map_while(Result::ok) {
                match parse_fault(&line) {
                    Some(f) => {
                        let _ = faults_tx.push(f);
                    }
                    None => eprintln!("unknown fault {line:?}"),
                }
            }
        })?;
    let began = std::time::Instant::now();
    let limit = seconds.map(std::time::Duration::from_secs_f64);
    while limit.is_none_or(|l| began.elapsed() < l) {
        while let Ok(f) = faults_rx.pop() {
            eprintln!("injecting {f:?}");
            board.inject(f);
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let sent = board.frames_sent();
    board.stop();
    Ok(sent)
}
