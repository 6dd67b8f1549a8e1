//! Two runs with different run ids on one host at the same time never exchange a message.

use std::time::Duration;

use quadgain_tests::*;

use crate::small_config;

#[test]
fn two_concurrent_runs_stay_apart() {
    let dir = temp_dir("two-runs");
    let cfg = small_config(&dir, 512, 1, 4, "sync");
    // The ids outlive the processes: dropping one removes its run's domain.
    let ids = ["a", "b"].map(|tag| run_id(&format!("iso-{tag}")));
    let mut learners = Vec::new();
    let mut actors = Vec::new();
    for (tag, id) in ["a", "b"].into_iter().zip(&ids) {
        let run = dir.join(tag);
        learners.push((
            run.clone(),
            Proc::spawn(
                &format!("learner-{tag}"),
                &mut learner_cmd(id, &run, &["--config", cfg.to_str().unwrap()]),
                &dir,
            ),
        ));
        // The same actor id in both runs: any crossing would show as a rejection or a
        // doubled sample count.
        actors.push(Proc::spawn(
            &format!("actor-{tag}"),
            &mut actor_cmd(id, &["--actor-id", "0"]),
            &dir,
        ));
    }
    for (run, l) in &mut learners {
        let (st, out) = l.expect_exit(Duration::from_secs(60));
        assert!(st.success(), "{}: {}", l.name, l.log());
        let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
        assert_eq!(s["messages_rejected"], 0, "{}: {s}", l.name);
        assert_eq!(s["fragments_accepted"], 4, "{}: {s}", l.name);
        for m in metrics(run) {
            assert_eq!(m["samples"], 512);
            assert_eq!(m["actors_alive"], 1);
        }
    }
    for a in &mut actors {
        let (st, _) = a.expect_exit(Duration::from_secs(15));
        assert!(st.success(), "{}: {}", a.name, a.log());
    }
}
