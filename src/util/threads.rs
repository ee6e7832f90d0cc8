//! This process's threads, by name (Linux `/proc/self/task/*/comm`, names cut to 15 bytes).

/// How many of this process's threads have a name starting with `prefix` (0 off Linux).
pub fn count_named(prefix: &str) -> usize {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else { return 0 };
    tasks
        .filter_map(Result::ok)
        .filter_map(|t| std::fs::read_to_string(t.path().join("comm")).ok())
        .filter(|n| n.starts_with(prefix))
        .count()
}

#[cfg(test)]
#[test]
fn a_named_thread_is_counted_while_it_runs() {
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let t = std::thread::Builder::new().name("pf-count-probe".into()).spawn(move || rx.recv()).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    assert_eq!(count_named("pf-count-probe"), 1);
    drop(tx);
    t.join().unwrap().unwrap_err();
    assert_eq!(count_named("pf-count-probe"), 0);
}
