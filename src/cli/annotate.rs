//! `playfusion annotate RECORDING... [--annotations FILE]`: the hindsight annotation page for rosbag2
//! recordings, served on localhost (docs/annotate.md).

use crate::annotate::completion::{CompletionProposer, DoneRule};
use crate::annotate::server::{open_recordings, router, App, LeRobotOpen, Opened};
use crate::annotate::session::Session;
use crate::annotate::suggest::Suggester;
use crate::data::lerobot::mapping::LeRobotMapping;
use crate::model::completion::CompletionRule;
use crate::model::sentence_encoder::SentenceEncoder;
use std::collections::BTreeMap;
use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

#[derive(clap::Args)]
pub struct Args {
    /// Recordings to label: rosbag2 bag folders, .mcap or .db3 files (segments name them by their
    /// folder or file name, as `dataset import` does), or a LeRobotDataset folder (each episode is a
    /// recording, named `episode_000003` as `dataset import --lerobot --annotations` reads them).
    #[arg(required = true)]
    recordings: Vec<PathBuf>,
    /// How a LeRobotDataset's features map to joints and cameras (config/dataset/lerobot_example.yaml);
    /// default: `observation.state` and every camera at its own size.
    #[arg(long)]
    lerobot_mapping: Option<PathBuf>,
    /// The annotations YAML to write (continued when it exists); saved on every change.
    #[arg(long, default_value = "annotations.yaml")]
    annotations: PathBuf,
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Address to listen on. Only this machine can reach the default; another address exposes the
    /// recordings to the network.
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    /// A policy checkpoint: its training instructions are suggested, and its horizon sets the
    /// shortest useful segment.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// A completion detector (`playfusion train-completion`) for "looks done" proposals: where each of
    /// the checkpoint's single-step training instructions became done. Default: the checkpoint's
    /// `NAME.completion.safetensors` beside it, when there is one. Needs `--checkpoint`.
    #[arg(long, requires = "checkpoint")]
    completion_detector: Option<PathBuf>,
    /// Propose no completions even when the checkpoint has a detector beside it.
    #[arg(long)]
    no_completion: bool,
    /// p(done) at or above which a task counts as done (the node's `completion.threshold`).
    #[arg(long, default_value_t = CompletionRule::default().threshold)]
    completion_threshold: f64,
    /// How long p(done) must have been under the threshold before, and over it after, s.
    #[arg(long, default_value_t = 1.0)]
    completion_hold_s: f64,
    /// How many watched instructions must become done together for a "looks done" proposal.
    #[arg(long, default_value_t = 3)]
    completion_agree: usize,
    /// The shortest useful segment without a checkpoint, s (the kitchen model's 16 steps of 0.1 s).
    #[arg(long, default_value_t = 1.6)]
    horizon_s: f64,
    /// Suggest instructions with all-MiniLM-L6-v2 (needs the model files; see docs/setup.md).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    suggest: bool,
}

/// The completion detector to propose with: the one named, else the checkpoint's beside it.
fn detector_path(a: &Args) -> Option<PathBuf> {
    if a.no_completion {
        return None;
    }
    a.completion_detector.clone().or_else(|| {
        let c = a.checkpoint.as_ref()?;
        let beside = c.with_file_name(format!("{}.completion.safetensors", c.file_stem()?.to_string_lossy()));
        beside.exists().then(|| {
            tracing::info!(target: "annotate", "completion proposals from {} (--no-completion turns them off)", beside.display());
            beside
        })
    })
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let (training, horizon_s) = match &a.checkpoint {
        Some(c) => {
            let config = crate::checkpoint::read_config(c)?;
            (crate::checkpoint::read_training_instructions(c)?, config.horizon as f64 * config.dt_s)
        }
        None => (Vec::new(), a.horizon_s),
    };
    let detector = detector_path(&a);
    let encoder = if a.suggest || detector.is_some() {
        match SentenceEncoder::load(None, tch::Device::Cpu) {
            Ok(e) => Some(e),
            Err(e) if detector.is_some() => anyhow::bail!("the completion detector needs the instruction encoder: {e}"),
            Err(e) => {
                tracing::warn!(target: "annotate", "no instruction suggestions: {e}");
                None
            }
        }
    } else {
        None
    };
    let mut proposer = match (&detector, &encoder) {
        (Some(path), Some(encoder)) => {
            let (d, _) = crate::checkpoint::load_completion(path, tch::Device::Cpu)?;
            let rule = DoneRule { threshold: a.completion_threshold, hold_s: a.completion_hold_s, agree: a.completion_agree };
            let p = CompletionProposer::new(d, rule, &training, encoder).map_err(anyhow::Error::msg)?;
            tracing::info!(target: "annotate", "watching {} instructions for completion", p.watched());
            Some(p)
        }
        _ => None,
    };
    let mapping = match &a.lerobot_mapping {
        Some(p) => LeRobotMapping::from_yaml_file(p).map_err(anyhow::Error::msg)?,
        None => LeRobotMapping::default(),
    };
    // LeRobotDatasets are imported here for the page; removed when the server stops.
    let scratch = tempfile::Builder::new().prefix("playfusion-annotate-").tempdir()?;
    let recordings = open_recordings(&a.recordings, &LeRobotOpen { mapping: &mapping, scratch: scratch.path() }, proposer.as_mut());
    let durations: BTreeMap<String, f64> = recordings
        .iter()
        .filter_map(|o| match o {
            Opened::Ok(r, _) => Some((r.name.clone(), r.duration_s)),
            Opened::Failed { .. } => None,
        })
        .collect();
    let session = Session::open(&a.annotations, durations, horizon_s).map_err(anyhow::Error::msg)?;
    let suggester = encoder.filter(|_| a.suggest).map(|e| Mutex::new(Suggester::new(e, training)));
    let app = Arc::new(App { recordings, session: Mutex::new(session), suggester });
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let addr = std::net::SocketAddr::new(a.bind, a.port);
        let listener =
            tokio::net::TcpListener::bind(addr).await.map_err(|e| anyhow::anyhow!("cannot listen on {addr}: {e}; pick another --port"))?;
        if !a.bind.is_loopback() {
            tracing::warn!(target: "annotate", "listening on {addr}: every machine that reaches it can read the recordings");
        }
        println!("annotate: open http://{addr}/ (saving to {}); Ctrl-C stops", a.annotations.display());
        axum::serve(listener, router(app))
            .with_graceful_shutdown(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await?;
        Ok(())
    })
}
