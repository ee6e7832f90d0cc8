//! `playfusion dataset inspect|import`: rosbag2 play recordings, checked and imported for training.

use crate::data::annotations::Annotations;
use crate::data::import::import_dataset;
use crate::data::inspect::inspect;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Topics, types, counts, rates and time spans of rosbag2 recordings (MCAP or sqlite3), with a
    /// decode check of every image, joint-state and command message.
    Inspect(InspectArgs),
    /// Align, resample and cache play recordings for training (see config/dataset/).
    Import(ImportArgs),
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
    /// Dataset config (YAML): bags, annotations, topics, joints, dt.
    #[arg(long)]
    config: PathBuf,
    /// Cache folder to write.
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    json: bool,
}

pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Inspect(a) => run_inspect(a),
        Command::Import(a) => run_import(a),
    }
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
    let summaries = import_dataset(&a.config, &a.out)?;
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
