//! `playfusion dataset inspect|import|export`: rosbag2 play recordings checked and imported for
//! training; LeRobotDatasets imported the same way; rosbag2 play exported as a LeRobotDataset.

use crate::data::annotations::Annotations;
use crate::data::import::import_dataset;
use crate::data::inspect::inspect;
use crate::data::lerobot::export::{export_lerobot, ExportOptions};
use crate::data::lerobot::import::import_lerobot;
use crate::data::lerobot::mapping::LeRobotMapping;
use crate::data::lerobot::video::VideoCodec;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Topics, types, counts, rates and time spans of rosbag2 recordings (MCAP or sqlite3), with a
    /// decode check of every image, joint-state and command message.
    Inspect(InspectArgs),
    /// Align, resample and cache play recordings for training (see config/dataset/): rosbag2 bags
    /// named by a dataset config, or a LeRobotDataset folder (v3.0 or v2.1) with --lerobot.
    Import(ImportArgs),
    /// Write rosbag2 play and its annotations (a dataset config) as a LeRobotDataset v3.0, which
    /// LeRobot's own LeRobotDataset loads and trains on.
    Export(ExportArgs),
}

#[derive(clap::Args)]
pub struct InspectArgs {
    /// Bag folders (with metadata.yaml) or single .mcap / .db3 files.
    #[arg(required = true)]
    bags: Vec<PathBuf>,
    /// Also check a hindsight-annotations YAML against these bags (segment bag names are the bags'
    /// folder or file names).
    #[arg(long)]
    annotations: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct ImportArgs {
    /// Dataset config (YAML): bags, annotations, topics, joints, dt. With --lerobot: the optional
    /// mapping of its features (config/dataset/lerobot_example.yaml).
    #[arg(long, required_unless_present = "lerobot")]
    config: Option<PathBuf>,
    /// A local LeRobotDataset folder (with meta/info.json) to import instead of bags.
    #[arg(long)]
    lerobot: Option<PathBuf>,
    /// With --lerobot: hindsight annotations (`playfusion annotate` on the dataset writes them) whose
    /// segments replace the dataset's own task labels for the episodes they name (`episode_000003`).
    #[arg(long, requires = "lerobot")]
    annotations: Option<PathBuf>,
    /// Cache folder to write.
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct ExportArgs {
    /// Dataset config (YAML) of the rosbag2 play to export, as `dataset import` takes it.
    #[arg(long)]
    config: PathBuf,
    /// LeRobotDataset folder to write (replaced only once the export is complete).
    #[arg(long)]
    lerobot: PathBuf,
    /// Video codec of the camera MP4s.
    #[arg(long, value_enum, default_value = "h264")]
    vcodec: VideoCodec,
    /// Constant rate factor of the encoder: lower keeps frames closer, files larger.
    #[arg(long, default_value_t = 18)]
    crf: u32,
    /// The task LeRobot records for frames no annotated segment covers.
    #[arg(long, default_value = "play")]
    unlabelled_task: String,
    /// info.json's robot_type.
    #[arg(long, default_value = "franka")]
    robot_type: String,
    #[arg(long)]
    json: bool,
}

pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Inspect(a) => run_inspect(a),
        Command::Import(a) => run_import(a),
        Command::Export(a) => run_export(a),
    }
}

fn run_export(a: ExportArgs) -> anyhow::Result<()> {
    let o = ExportOptions { codec: a.vcodec, crf: a.crf, unlabelled_task: a.unlabelled_task, robot_type: a.robot_type };
    let s = export_lerobot(&a.config, &a.lerobot, &o).map_err(anyhow::Error::msg)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    println!(
        "{}: LeRobotDataset v3.0, {} episodes, {} frames at {} fps, {} tasks, {:.1} MiB of video",
        a.lerobot.display(),
        s.episodes,
        s.frames,
        s.fps,
        s.tasks,
        s.video_bytes as f64 / 1048576.0
    );
    Ok(())
}

fn run_import_lerobot(root: &std::path::Path, a: &ImportArgs) -> anyhow::Result<()> {
    let mapping = match &a.config {
        Some(p) => LeRobotMapping::from_yaml_file(p).map_err(anyhow::Error::msg)?,
        None => LeRobotMapping::default(),
    };
    let s = import_lerobot(root, &mapping, a.annotations.as_deref(), &a.out).map_err(anyhow::Error::msg)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    let steps: usize = s.episodes.iter().map(|e| e.steps).sum();
    let segments: usize = s.episodes.iter().map(|e| e.segments).sum();
    let unlabelled: usize = s.episodes.iter().map(|e| e.unlabelled_frames).sum();
    println!(
        "{}: {} episodes from LeRobotDataset {} at {} fps, {steps} steps of {} s, {segments} segments, cameras {:?}, {unlabelled} unlabelled frames",
        a.out.display(),
        s.episodes.len(),
        s.codebase_version,
        s.fps,
        s.dt_s,
        s.cameras
    );
    Ok(())
}

fn run_inspect(a: InspectArgs) -> anyhow::Result<()> {
    let reports = a.bags.iter().map(|b| inspect(b)).collect::<Result<Vec<_>, _>>()?;
    if let Some(path) = a.annotations {
        let name = |b: &PathBuf| b.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        let durations = a.bags.iter().zip(&reports).map(|(b, r)| (name(b), r.duration_s)).collect();
        let ann = Annotations::from_yaml_file(&path)?;
        ann.validate(&path, &durations)?;
        let distinct: std::collections::BTreeSet<&str> = ann.segments.iter().map(|s| s.instruction.as_str()).collect();
        eprintln!("{}: {} segments, {} distinct instructions, all within their bags", path.display(), ann.segments.len(), distinct.len());
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&reports)?);
        return Ok(());
    }
    for r in &reports {
        println!("{} ({:.1} s)", r.path, r.duration_s);
        for t in &r.topics {
            println!(
                "  {:<40} {:<34} {:>6} msgs {:>7.1} Hz  {}",
                t.name,
                t.type_name,
                t.count,
                t.rate_hz,
                t.detail.as_deref().unwrap_or("")
            );
            if let Some(e) = &t.first_error {
                println!("    {} undecodable, first: {e}", t.undecodable);
            }
        }
    }
    Ok(())
}

fn run_import(a: ImportArgs) -> anyhow::Result<()> {
    if let Some(root) = &a.lerobot {
        return run_import_lerobot(root, &a);
    }
    let config = a.config.as_ref().expect("clap requires --config without --lerobot");
    let summaries = import_dataset(config, &a.out)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summaries)?);
        return Ok(());
    }
    let steps: usize = summaries.iter().map(|s| s.steps).sum();
    let hours: f64 = summaries.iter().map(|s| s.duration_s).sum::<f64>() / 3600.0;
    println!("{}: {} episodes, {steps} steps, {hours:.3} h", a.out.display(), summaries.len());
    for s in &summaries {
        println!(
            "  {}: {} steps ({:.1} s), {} segments, rates {:?}, {} unsorted / {} duplicate stamps",
            s.bag, s.steps, s.duration_s, s.segments, s.rates_hz, s.warnings.unsorted_stamps, s.warnings.duplicate_stamps
        );
    }
    Ok(())
}
