//! `playfusion annotate RECORDING... [--annotations FILE]`: the hindsight annotation page for rosbag2
//! recordings, served on localhost (docs/annotate.md).

use crate::annotate::server::{open_recordings, router, App, Opened};
use crate::annotate::session::Session;
use crate::annotate::suggest::Suggester;
use std::collections::BTreeMap;
use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

#[derive(clap::Args)]
pub struct Args {
    /// rosbag2 recordings to label (bag folders, .mcap or .db3 files); segments name them by their
    /// folder or file name, as `dataset import` does.
    #[arg(required = true)]
    recordings: Vec<PathBuf>,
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
    /// The shortest useful segment without a checkpoint, s (the kitchen model's 16 steps of 0.1 s).
    #[arg(long, default_value_t = 1.6)]
    horizon_s: f64,
    /// Suggest instructions with all-MiniLM-L6-v2 (needs the model files; see docs/setup.md).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    suggest: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let recordings = open_recordings(&a.recordings);
    let durations: BTreeMap<String, f64> = recordings
        .iter()
        .filter_map(|o| match o {
            Opened::Ok(r, _) => Some((r.name.clone(), r.duration_s)),
            Opened::Failed { .. } => None,
        })
        .collect();
    let (training, horizon_s) = match &a.checkpoint {
        Some(c) => {
            let config = crate::checkpoint::read_config(c)?;
            (crate::checkpoint::read_training_instructions(c)?, config.horizon as f64 * config.dt_s)
        }
        None => (Vec::new(), a.horizon_s),
    };
    let session = Session::open(&a.annotations, durations, horizon_s).map_err(anyhow::Error::msg)?;
    let suggester = if a.suggest {
        match crate::model::sentence_encoder::SentenceEncoder::load(None, tch::Device::Cpu) {
            Ok(e) => Some(Mutex::new(Suggester::new(e, training))),
            Err(e) => {
                tracing::warn!(target: "annotate", "no instruction suggestions: {e}");
                None
            }
        }
    } else {
        None
    };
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
