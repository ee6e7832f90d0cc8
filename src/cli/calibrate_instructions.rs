//! `playfusion calibrate-instructions`: fits the accept/refuse decision of a checkpoint on a calibration
//! set (config/instructions/*.yaml; docs/instructions.md) and writes it into the checkpoint, with the
//! held-out ROC as JSON and PNG. model/instruction_acceptance.rs says what is fitted.

use crate::checkpoint;
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::instruction_acceptance::{fit, roc, AcceptanceModel, Features, Rate};
use crate::model::instruction_check::InstructionCheck;
use crate::model::instruction_index::InstructionIndex;
use crate::model::sentence_encoder::SentenceEncoder;
use crate::util::plot::{draw_panels, Panel, Series};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// The policy checkpoint whose training instructions define the learned tasks.
    #[arg(long)]
    checkpoint: PathBuf,
    /// The calibration set (YAML: `accept.{fit,held_out}`, `refuse.<kind>.{fit,held_out}`).
    #[arg(long, default_value = "config/instructions/kitchen_calibration.yaml")]
    calibration_set: PathBuf,
    /// Where to write the calibrated checkpoint (default: over --checkpoint).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Folder for roc.json and roc.png (default: beside the output, `<stem>.calibration/`).
    #[arg(long)]
    report_dir: Option<PathBuf>,
    /// L2 penalty of the logistic classifier.
    #[arg(long, default_value_t = 1e-3)]
    l2: f64,
    /// Gradient-descent iterations.
    #[arg(long, default_value_t = 3000)]
    iterations: usize,
    /// all-MiniLM-L6-v2 folder (default: $PLAYFUSION_MINILM_DIR, then the project venv).
    #[arg(long)]
    model_dir: Option<PathBuf>,
}

/// A part of the calibration set.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Part {
    fit: Vec<String>,
    held_out: Vec<String>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationSet {
    accept: Part,
    refuse: BTreeMap<String, Part>,
}

fn read_set(path: &Path) -> anyhow::Result<CalibrationSet> {
    let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("cannot read the calibration set {}: {e}", path.display()))?;
    let set: CalibrationSet = serde_yaml::from_str(&text).map_err(|e| {
        anyhow::anyhow!("{}: {e} (expected accept.fit, accept.held_out and refuse.<kind>.fit/held_out lists)", path.display())
    })?;
    for (name, part) in std::iter::once(("accept", &set.accept)).chain(set.refuse.iter().map(|(k, p)| (k.as_str(), p))) {
        if part.fit.is_empty() || part.held_out.is_empty() {
            anyhow::bail!("{}: {name} needs at least one `fit` and one `held_out` request", path.display());
        }
    }
    Ok(set)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let set = read_set(&a.calibration_set)?;
    let served = checkpoint::load_served(&a.checkpoint, tch::Device::Cpu)?;
    let training = served.training_instructions().to_vec();
    if training.is_empty() {
        anyhow::bail!("{} lists no training instructions: there are no learned tasks to calibrate against", a.checkpoint.display());
    }
    let encoder = SentenceEncoder::load(a.model_dir.as_deref(), tch::Device::Cpu)?;
    let mut cache = EmbeddingCache::new(4096);
    let index = InstructionIndex::build(&encoder, &mut cache, &training)?;
    let refused_fit: Vec<String> = set.refuse.values().flat_map(|p| p.fit.clone()).collect();
    let mut embed = |t: &str| -> anyhow::Result<Vec<f32>> { Ok(cache.get_or_embed(&encoder, t)?) };
    // The check without a decision gives the features; the refused examples enter through a stub model.
    let stub = AcceptanceModel {
        weights: vec![],
        bias: 0.0,
        threshold: 0.0,
        refused_examples: refused_fit.clone(),
        roc: vec![],
        auc: f64::NAN,
        rates: vec![],
        calibration_set: String::new(),
    };
    let check = InstructionCheck::new(index, Some(stub), -1.0, &mut embed)?;
    let singles = check.singles().to_vec();
    let mut embeddings = std::collections::HashMap::new();
    let every = set
        .accept
        .fit
        .iter()
        .chain(&set.accept.held_out)
        .chain(set.refuse.values().flat_map(|p| p.fit.iter().chain(&p.held_out)))
        .chain(&singles);
    for t in every {
        embeddings.insert(t.clone(), embed(t)?);
    }
    let features = |texts: &[String]| -> Vec<Features> { texts.iter().map(|t| check.features(&embeddings[t], None)).collect() };
    let mut positives = features(&set.accept.fit);
    for (i, t) in singles.iter().enumerate() {
        positives.push(check.features(&embeddings[t], Some(i)));
    }
    let negatives = features(&refused_fit);
    println!(
        "fitting on {} accepted ({} training instructions, each left out) and {} refused requests",
        positives.len(),
        singles.len(),
        negatives.len()
    );
    let (weights, bias) = fit(&positives, &negatives, a.l2, a.iterations);
    let mut model = AcceptanceModel {
        weights,
        bias,
        threshold: 0.0,
        refused_examples: refused_fit,
        roc: vec![],
        auc: 0.0,
        rates: vec![],
        calibration_set: a.calibration_set.display().to_string(),
    };
    // The operating point: no refused request of the fitting part accepted.
    model.threshold = negatives.iter().map(|f| model.score(f)).fold(f64::NEG_INFINITY, f64::max) + 1e-6;
    let score = |m: &AcceptanceModel, texts: &[String]| -> Vec<f64> { features(texts).iter().map(|f| m.score(f)).collect() };
    let held_pos = score(&model, &set.accept.held_out);
    let mut held_neg = Vec::new();
    let mut rates = vec![rate("accept", "held_out", &set.accept.held_out, &held_pos, model.threshold, true)];
    rates.push(rate("accept", "fit", &set.accept.fit, &score(&model, &set.accept.fit), model.threshold, true));
    for (kind, part) in &set.refuse {
        let s = score(&model, &part.held_out);
        rates.push(rate(kind, "held_out", &part.held_out, &s, model.threshold, false));
        rates.push(rate(kind, "fit", &part.fit, &score(&model, &part.fit), model.threshold, false));
        held_neg.extend(s);
    }
    let (points, auc) = roc(&held_pos, &held_neg);
    (model.roc, model.auc, model.rates) = (points, auc, rates);
    let out = a.out.clone().unwrap_or_else(|| a.checkpoint.clone());
    checkpoint::write_acceptance(&a.checkpoint, &model, &out)?;
    let dir = a.report_dir.clone().unwrap_or_else(|| out.with_extension("calibration"));
    write_report(&dir, &model)?;
    for r in &model.rates {
        println!(
            "  {:<10} {:<9} accepted {:>3}/{:<3} {}",
            r.kind,
            r.part,
            r.accepted,
            r.total,
            if r.wrong.is_empty() { String::new() } else { format!("wrong: {:?}", r.wrong) }
        );
    }
    println!(
        "held-out ROC area {auc:.3}; threshold {:.3}; wrote {} and {}/roc.{{json,png}}",
        model.threshold,
        out.display(),
        dir.display()
    );
    Ok(())
}

fn rate(kind: &str, part: &str, texts: &[String], scores: &[f64], threshold: f64, positive: bool) -> Rate {
    let accepted = scores.iter().filter(|&&s| s >= threshold).count();
    let wrong = texts.iter().zip(scores).filter(|(_, &s)| (s >= threshold) != positive).map(|(t, _)| t.clone()).collect();
    Rate { kind: kind.into(), part: part.into(), accepted, total: texts.len(), wrong }
}

fn write_report(dir: &Path, model: &AcceptanceModel) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let report = serde_json::json!({ "auc": model.auc, "threshold": model.threshold, "rates": model.rates, "roc": model.roc });
    crate::util::durable::write(&dir.join("roc.json"), serde_json::to_string_pretty(&report)?)?;
    let curve: Vec<(f64, f64)> = model.roc.iter().map(|p| (p.fpr, p.tpr)).collect();
    let point = model.roc.iter().rfind(|p| p.threshold >= model.threshold).map_or((0.0, 0.0), |p| (p.fpr, p.tpr));
    let panel = Panel {
        title: format!("accept/refuse on the held-out requests (ROC area {:.3})", model.auc),
        x_label: "refused requests accepted (false positive rate)".into(),
        y_label: "valid paraphrases accepted (true positive rate)".into(),
        series: vec![
            Series { label: "ROC".into(), points: curve, colour: 0, dashed: false },
            Series { label: "chance".into(), points: vec![(0.0, 0.0), (1.0, 1.0)], colour: 7, dashed: true },
            Series {
                label: "operating point".into(),
                points: vec![(point.0 - 0.03, point.1), (point.0 + 0.03, point.1)],
                colour: 1,
                dashed: false,
            },
            Series { label: String::new(), points: vec![(point.0, point.1 - 0.05), (point.0, point.1 + 0.05)], colour: 1, dashed: false },
        ],
    };
    draw_panels(&dir.join("roc.png"), &[panel], 1)?;
    Ok(())
}
