//! A short mission in the dashboard: the operator starts a trial, the robot's camera has the
//! one object in view within 3 m from the start, it counts as found a second later, the
//! results card shows this trial beside the seed's Table 7.1, and the rating given there is
//! saved with the trial. Picture: tests/artifacts/mission.png.

use super::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_short_mission_ends_in_the_results_card_and_keeps_the_rating() {
    let dir = tempfile::tempdir().unwrap();
    let mission = crate::util::one_box_mission(dir.path());
    let trials = dir.path().join("trials.jsonl");
    let d = Dashboard::open(tracksight::config::ServeArgs {
        mission: Some(mission.display().to_string()),
        trials_out: Some(trials.clone()),
        ..Default::default()
    })
    .await;
    let c = &d.c;
    wait_text(c, "mission-name", "the mission's name", |t| t == "one-box").await;
    d.take_control().await;
    click_id(c, "mission-start").await;
    let card = wait_js(
        c,
        "the results card",
        Duration::from_secs(30),
        r#"const card = document.getElementById("mission-result");
           if (card.hidden) return null;
           return { title: document.getElementById("mission-result-title").textContent,
                    table: document.getElementById("mission-table").innerText,
                    trial: card.dataset.trial };"#,
    )
    .await;
    eprintln!("results card: {card}");
    assert!(
        card["title"]
            .as_str()
            .unwrap()
            .contains("all objects found"),
        "{card}"
    );
    let table = card["table"].as_str().unwrap();
    assert!(table.contains("this trial (warn)"), "{card}");
    assert!(table.contains("1 of 1"), "{card}");
    assert!(
        table.contains("2:48"),
        "the seed's traditional time: {card}"
    );
    d.screenshot("mission.png").await;
    c.execute(
        r#"document.getElementById("mission-rating").value = "4";
           document.getElementById("mission-comment").value = "the rumble helped";"#,
        vec![],
    )
    .await
    .unwrap();
    click_id(c, "mission-rate").await;
    wait_text(c, "mission-rated", "the thanks", |t| t.contains("saved")).await;
    // The server appends the rating after the trial; its reply is the file growing.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let text = loop {
        let text = std::fs::read_to_string(&trials).unwrap_or_default();
        if text.lines().count() >= 2 || std::time::Instant::now() > deadline {
            break text;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let read = tracksight::study::report::read("trials.jsonl", &text).unwrap();
    assert_eq!(read.len(), 1, "{text}");
    let t = &read[0];
    assert_eq!(t.id.as_deref(), card["trial"].as_str(), "{text}");
    assert_eq!(
        (t.found, t.objects, t.end.as_str()),
        (1, 1, "all_found"),
        "{text}"
    );
    assert_eq!(t.condition, tracksight::mission::Condition::Warn);
    assert!(
        t.time_s >= 0.99 && t.time_s < 10.0,
        "found within the hold and a few seconds: {text}"
    );
    assert_eq!(t.rating, Some(4.0), "{text}");
    assert_eq!(t.comment.as_deref(), Some("the rumble helped"));
    d.close().await;
}
