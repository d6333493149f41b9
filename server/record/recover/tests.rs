use super::*;
use std::sync::Arc;

/// A recording of `n` messages on two topics in chunks of about 1 kB, with an attachment
/// and a metadata record, finished.
fn recording(n: u64) -> Vec<u8> {
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .chunk_size(Some(1024))
        .create(&mut buf)
        .unwrap();
    let schema = Arc::new(mcap::Schema {
        id: 1,
        name: "t".into(),
        encoding: "jsonschema".into(),
        data: std::borrow::Cow::Borrowed(br#"{"type":"object","properties":{}}"#),
    });
    let channel = |id, topic: &str| {
        Arc::new(mcap::Channel {
            id,
            topic: topic.into(),
            schema: Some(schema.clone()),
            message_encoding: "json".into(),
            metadata: Default::default(),
        })
    };
    let (a, b) = (channel(1, "/a"), channel(2, "/b"));
    w.attach(&mcap::Attachment {
        log_time: 1,
        create_time: 1,
        name: "terrain.json".into(),
        media_type: "application/json".into(),
        data: std::borrow::Cow::Borrowed(b"{}"),
    })
    .unwrap();
    w.write_metadata(&mcap::records::Metadata {
        name: "session".into(),
        metadata: [("robot".to_string(), "STORM".to_string())].into(),
    })
    .unwrap();
    for k in 0..n {
        let data = format!("{{\"k\":{k},\"pad\":\"{}\"}}", "x".repeat(40));
        w.write(&mcap::Message {
            channel: if k % 3 == 0 { b.clone() } else { a.clone() },
            sequence: k as u32,
            log_time: 1_000 + k,
            publish_time: 1_000 + k,
            data: std::borrow::Cow::Owned(data.into_bytes()),
        })
        .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    buf.into_inner()
}

/// The first `n` messages of a whole file: (topic, sequence, log time, data).
fn messages(bytes: &[u8], n: usize) -> Vec<(String, u32, u64, Vec<u8>)> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .take(n)
        .map(|m| m.unwrap())
        .map(|m| {
            (
                m.channel.topic.clone(),
                m.sequence,
                m.log_time,
                m.data.to_vec(),
            )
        })
        .collect()
}

#[test]
fn a_cut_recording_is_copied_to_its_cut_with_a_summary_and_a_whole_one_entirely() {
    let dir = tempfile::tempdir().unwrap();
    let whole = recording(300);
    let cut_at = whole.len() * 6 / 10;
    let input = dir.path().join("run.mcap");
    std::fs::write(&input, &whole[..cut_at]).unwrap();
    let readable = mcap::MessageStream::new_with_options(
        &whole[..cut_at],
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .unwrap()
    .take_while(Result::is_ok)
    .count() as u64;
    assert!(readable > 50 && readable < 300, "{readable}");

    let out = default_out(&input);
    assert_eq!(out, dir.path().join("run-recovered.mcap"));
    let r = recover(&input, &out).unwrap();
    assert!(r.was_cut && r.stopped.is_some(), "{r:?}");
    assert_eq!(r.messages, readable);
    assert_eq!((r.attachments, r.metadata), (1, 1));
    let copy = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&copy).unwrap().expect("a summary");
    assert_eq!(summary.stats.unwrap().message_count, readable);
    assert_eq!(summary.attachment_indexes.len(), 1);
    assert_eq!(summary.metadata_indexes.len(), 1);
    // The messages are the same, with their times and sequence numbers.
    assert_eq!(
        messages(&copy, usize::MAX),
        messages(&whole, readable as usize)
    );
    assert_eq!(r.topics.values().sum::<u64>(), readable);

    // Not over an existing file.
    assert!(matches!(
        recover(&input, &out),
        Err(RecoverError::Exists(_))
    ));
    // A whole file is copied whole.
    let whole_in = dir.path().join("whole.mcap");
    std::fs::write(&whole_in, &whole).unwrap();
    let r = recover(&whole_in, &dir.path().join("whole-copy.mcap")).unwrap();
    assert_eq!((r.messages, r.was_cut, r.stopped), (300, false, None));
}

#[test]
fn what_is_not_a_recording_is_refused_in_plain_words() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.mcap");
    std::fs::write(&text, b"hello").unwrap();
    let e = recover(&text, &dir.path().join("o.mcap")).unwrap_err();
    assert!(e.to_string().contains("not an MCAP recording"), "{e}");
    let missing = recover(&dir.path().join("none.mcap"), &dir.path().join("o.mcap")).unwrap_err();
    assert!(missing.to_string().starts_with("cannot read"), "{missing}");
    // Only the magic and a header: nothing to recover.
    let whole = recording(10);
    let head = dir.path().join("head.mcap");
    std::fs::write(&head, &whole[..40]).unwrap();
    let e = recover(&head, &dir.path().join("o.mcap")).unwrap_err();
    assert!(matches!(e, RecoverError::Empty(_)), "{e}");
    assert!(!dir.path().join("o.mcap").exists());
}
