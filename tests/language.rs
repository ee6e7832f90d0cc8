//! all-MiniLM-L6-v2 in Rust: real semantics (paraphrases cluster), hostile input handled in bounded
//! time without panics, and the embedding cache.

use playfusion::model::embedding_cache::EmbeddingCache;
use playfusion::model::sentence_encoder::SentenceEncoder;
use std::time::Instant;
use tch::Device;

fn encoder() -> SentenceEncoder {
    SentenceEncoder::load(None, Device::Cpu).expect("bootstrap installs all-MiniLM-L6-v2 into .venv")
}

fn cos(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[test]
fn paraphrases_are_closer_to_each_other_than_to_other_commands() {
    let enc = encoder();
    let groups = [
        vec!["open the microwave", "pull the microwave door open", "could you open the microwave?"],
        vec!["turn on the light switch", "switch the light on", "flip the lights on"],
        vec!["move the kettle to the back burner", "put the kettle on the rear stove", "slide the kettle backwards onto the burner"],
        vec!["slide the cabinet door to the right", "push the sliding cabinet open", "open the sliding cupboard"],
    ];
    let emb: Vec<Vec<Vec<f32>>> = groups.iter().map(|g| g.iter().map(|t| enc.embed(t).unwrap()).collect()).collect();
    for (gi, g) in emb.iter().enumerate() {
        for (i, a) in g.iter().enumerate() {
            let within = g.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, b)| cos(a, b)).fold(f32::MAX, f32::min);
            let across =
                emb.iter().enumerate().filter(|(h, _)| *h != gi).flat_map(|(_, o)| o.iter().map(|b| cos(a, b))).fold(f32::MIN, f32::max);
            assert!(within > across, "{:?}: least similar paraphrase {within:.3} <= most similar other command {across:.3}", groups[gi][i]);
        }
    }
}

#[test]
fn huge_and_control_character_instructions_are_embedded_in_bounded_time() {
    let enc = encoder();
    let huge = "open the microwave ".repeat(1 << 16); // ~1.2 MB
    assert!(huge.len() > 1_000_000);
    enc.embed("warm up").unwrap();
    let t = Instant::now();
    let e = enc.embed(&huge).unwrap();
    let ms = t.elapsed().as_millis();
    assert_eq!(e.len(), 384);
    assert_eq!(enc.token_ids(&huge).unwrap().len(), 256, "truncated at 256 tokens");
    assert!(ms < 2000, "1 MB instruction took {ms} ms");
    let norm: f32 = e.iter().map(|x| x * x).sum::<f32>().sqrt();
    assert!((norm - 1.0).abs() < 1e-4);
    for nasty in [
        "\u{0}\u{1}\u{7f}open\u{1b}[31m the microwave",
        "\u{feff}\u{200b}",
        "\u{0}",
        "",
        "🦾".repeat(10_000).as_str(),
        "\u{d7ff}\u{e000}\u{10ffff}",
    ] {
        let e = enc.embed(nasty).unwrap();
        assert!(e.iter().all(|x| x.is_finite()), "{nasty:?} gives a finite embedding");
    }
    // Control characters are cleaned like the reference tokenizer does: same tokens as the clean text.
    assert_eq!(enc.token_ids("open\u{0} the\u{7} microwave").unwrap(), enc.token_ids("open the microwave").unwrap());
}

#[test]
fn batch_equals_single_and_cache_embeds_each_text_once() {
    let enc = encoder();
    let texts = ["open the microwave", "turn on the light", "open the microwave", "a much longer instruction with many more tokens in it"];
    let batch = enc.embed_batch(&texts).unwrap();
    for (i, t) in texts.iter().enumerate() {
        let single = enc.embed(t).unwrap();
        let row = Vec::<f32>::try_from(&batch.get(i as i64)).unwrap();
        let diff = single.iter().zip(&row).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(diff < 1e-5, "padding changes {t:?} by {diff}");
    }
    let mut cache = EmbeddingCache::new(2);
    let all = cache.embed_all(&enc, &texts, 64).unwrap();
    assert_eq!(all.len(), 4);
    assert_eq!(all[0], all[2]);
    let (_, misses) = cache.stats();
    assert_eq!(misses, 3, "3 distinct texts, each embedded once");
    assert_eq!(cache.len(), 2, "bounded by its capacity");
    let before = cache.stats();
    cache.get_or_embed(&enc, "open the microwave").unwrap();
    cache.get_or_embed(&enc, "open the microwave").unwrap();
    assert_eq!(cache.stats().0 + cache.stats().1, before.0 + before.1 + 2);
    assert!(cache.stats().0 > before.0, "a repeated instruction is a hit");
}

#[test]
fn missing_model_folder_names_the_path_and_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let e = SentenceEncoder::load(Some(dir.path()), Device::Cpu).err().unwrap().to_string();
    assert!(e.contains("lacks config.json") && e.contains(&dir.path().display().to_string()) && e.contains("bootstrap.sh"), "{e}");
}
