//! The bus's parts (`sinsbench-bus`), each checked on its own: the driver over an
//! in-process Zenoh session on `tcp/127.0.0.1:0`, the queues, run keys, ports, the
//! session configuration and the transport log's counters. (In the integration binary,
//! not as the crate's unit tests: a unit-test build of the bus compiles its zenoh and
//! tokio code a second time.)

/// The driver itself, with a small core over an in-process session.
mod driver {
    use sinsbench_bus::driver::{ByteGate, run};
    use sinsbench_cores::{
        Action, Congestion, Core, Deadline, Event, Now, Publication, Step, SubKind, Subscription,
        Wiring,
    };
    use std::time::Duration;
    use tokio::sync::watch;

    /// A core that publishes `n` messages on its own key once someone subscribes, reads
    /// them back, and is done when it has all of them (or at the deadline).
    struct Echo {
        key: String,
        n: u64,
        sent: u64,
        got: Vec<u64>,
        matched: bool,
        deadline: Duration,
    }

    impl Core for Echo {
        type Outcome = Vec<u64>;
        type Output = std::convert::Infallible;
        fn wiring(&self) -> Wiring {
            Wiring {
                subscriptions: vec![Subscription {
                    key: self.key.clone(),
                    kind: SubKind::Queue,
                }],
                publishers: vec![Publication {
                    key: self.key.clone(),
                    congestion: Congestion::Block,
                    watch_matching: true,
                }],
                queryables: Vec::new(),
                tick: None,
            }
        }
        fn handle(&mut self, now: Now, e: Event<'_>) {
            match e {
                Event::Matched { matched, .. } => self.matched = matched,
                Event::Message {
                    payload,
                    source,
                    received_unix_ns,
                    ..
                } => {
                    assert_eq!(source, Some(&b"me"[..]));
                    // Stamped in the subscription's callback, before the driver fed it.
                    assert!(
                        received_unix_ns.is_some_and(|r| r > 0 && r <= now.unix_ns),
                        "received at {received_unix_ns:?}, fed at {}",
                        now.unix_ns
                    );
                    self.got
                        .push(u64::from_le_bytes(payload.try_into().unwrap()));
                }
                _ => {}
            }
        }
        fn step(&mut self, now: Now) -> Step<Vec<u64>> {
            // (Echo hands nothing to a service.)
            if self.got.len() as u64 == self.n || now.mono > self.deadline {
                return Step::Done(std::mem::take(&mut self.got));
            }
            if self.matched && self.sent < self.n {
                self.sent += 1;
                return Step::Act(Action::Publish {
                    publisher: 0,
                    payload: self.sent.to_le_bytes().to_vec(),
                    attachment: Some(b"me".to_vec()),
                });
            }
            Step::Wait {
                until: Some(Deadline::coarse(self.deadline)),
            }
        }
    }

    /// A session of its own on `tcp/127.0.0.1:0`, no scouting.
    async fn local_session() -> zenoh::Session {
        let mut c = zenoh::Config::default();
        c.insert_json5("listen/endpoints", r#"["tcp/127.0.0.1:0"]"#)
            .unwrap();
        c.insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        zenoh::open(c).await.unwrap()
    }

    /// A core that only waits and counts what comes, until `n` or its deadline.
    struct Count {
        key: String,
        n: usize,
        got: usize,
        deadline: Duration,
    }

    impl Core for Count {
        type Outcome = usize;
        type Output = std::convert::Infallible;
        fn wiring(&self) -> Wiring {
            Wiring {
                subscriptions: vec![Subscription {
                    key: self.key.clone(),
                    kind: SubKind::Queue,
                }],
                ..Wiring::default()
            }
        }
        fn handle(&mut self, _now: Now, e: Event<'_>) {
            if matches!(e, Event::Message { .. }) {
                self.got += 1;
            }
        }
        fn step(&mut self, now: Now) -> Step<usize> {
            if self.got == self.n || now.mono > self.deadline {
                return Step::Done(self.got);
            }
            Step::Wait {
                until: Some(Deadline::coarse(self.deadline)),
            }
        }
    }

    /// A burst that comes while the core waits is read to its end, though the driver
    /// reads a queue `driver::FEED_CHUNK` messages at a time and the burst's wake-ups
    /// collapse into one: it does not sleep while a queue may hold more.
    #[test]
    fn a_burst_that_comes_while_the_core_waits_is_read_to_its_end() {
        let rt = tokio::runtime::Runtime::new().unwrap();
        rt.block_on(async {
            let session = local_session().await;
            let key = "driver-test/burst";
            let (_tx, rx) = watch::channel(false);
            let core = Count {
                key: key.into(),
                n: 200,
                got: 0,
                deadline: Duration::from_secs(5),
            };
            let publisher = session.clone();
            let burst = tokio::spawn(async move {
                tokio::time::sleep(Duration::from_millis(300)).await;
                for _ in 0..200 {
                    publisher.put(key, vec![0u8; 8]).await.unwrap();
                }
            });
            let got = run(&session, core, rx).await.unwrap();
            burst.await.unwrap();
            assert_eq!(got, 200);
            session.close().await.unwrap();
        });
    }

    #[test]
    fn a_queue_holds_at_most_its_bytes_but_always_one_message() {
        let gate = ByteGate::new(100);
        assert!(gate.acquire(1000), "one message always fits");
        gate.release(1000);
        assert!(gate.acquire(60) && gate.acquire(40));
        // Full: a callback waits until the driver reads, or is gone.
        let (g, t0) = (gate.clone(), std::time::Instant::now());
        let waiting = std::thread::spawn(move || (g.acquire(1), t0.elapsed()));
        std::thread::sleep(Duration::from_millis(100));
        gate.release(60);
        let (got, waited) = waiting.join().unwrap();
        assert!(got && waited >= Duration::from_millis(100));
        let g = gate.clone();
        let waiting = std::thread::spawn(move || g.acquire(100));
        std::thread::sleep(Duration::from_millis(50));
        gate.close();
        assert!(!waiting.join().unwrap(), "the driver is gone");
    }

    #[test]
    fn a_core_publishes_and_hears_its_own_messages_in_order_over_zenoh() {
        let rt = tokio::runtime::Runtime::new().unwrap();
        rt.block_on(async {
            let session = local_session().await;
            let (_tx, rx) = watch::channel(false);
            let core = Echo {
                key: "driver-test/echo".into(),
                n: 2000,
                sent: 0,
                got: Vec::new(),
                matched: false,
                deadline: Duration::from_secs(20),
            };
            let got = run(&session, core, rx).await.unwrap();
            assert_eq!(got, (1..=2000).collect::<Vec<_>>());
            session.close().await.unwrap();
        });
    }
}

mod ports {
    use sinsbench_bus::ports::*;
    use std::net::TcpListener;

    #[test]
    fn ports_are_distinct_bindable_and_outside_the_ephemeral_range() {
        let ports: Vec<u16> = (0..50).map(|_| free_local_port().unwrap()).collect();
        let mut sorted = ports.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), ports.len(), "a port handed out twice");
        if let Some((first, last)) = ephemeral_range() {
            for p in &ports {
                assert!(
                    !(first..=last).contains(&u32::from(*p)),
                    "{p} is in the ephemeral range {first}-{last}"
                );
            }
        }
        let l = TcpListener::bind(("127.0.0.1", ports[0])).expect("bindable");
        drop(l);
    }
}

mod auth {
    use sinsbench_bus::auth::*;

    #[test]
    fn a_signed_message_verifies_and_any_change_makes_it_foreign() {
        let k = RunKey::new(b"0123456789abcdef-run-key".to_vec()).unwrap();
        let a = k.sign("p/r/imu/batch", b"1b2c", b"payload");
        assert_eq!(
            k.verify("p/r/imu/batch", &a, b"payload"),
            Ok(b"1b2c".to_vec())
        );
        // Another payload, key or id under the same tag; another key; no tag.
        let other = |r: Result<Vec<u8>, Vec<u8>>| String::from_utf8(r.unwrap_err()).unwrap();
        assert!(other(k.verify("p/r/imu/batch", &a, b"payloaD")).starts_with("1b2c (a wrong"));
        assert!(other(k.verify("p/r/table/plan", &a, b"payload")).contains("wrong"));
        let mut copied = b"ffff".to_vec();
        copied.extend_from_slice(&a[4..]);
        assert!(other(k.verify("p/r/imu/batch", &copied, b"payload")).starts_with("ffff ("));
        let k2 = RunKey::new(b"another key of 16+ bytes".to_vec()).unwrap();
        assert!(k2.verify("p/r/imu/batch", &a, b"payload").is_err());
        assert!(other(k.verify("p/r/imu/batch", b"1b2c", b"payload")).contains("no run-key tag"));
        assert!(other(k.verify("p/r/imu/batch", b"1b2c:zz", b"payload")).contains("malformed"));
    }

    #[test]
    fn keys_outside_their_bounds_are_refused_naming_the_limit() {
        assert!(RunKey::new(vec![1; 15]).unwrap_err().contains("16 to 1024"));
        assert!(RunKey::new(vec![1; 1025]).is_err());
        assert!(RunKey::new(vec![1; 16]).is_ok());
    }
}

mod transport_log {
    use sinsbench_bus::transport_log::{
        dropped_for_size, handshakes_timed_out, layer, links_refused,
    };

    /// Zenoh's receive module, where the dropped-for-size line is logged.
    const RX: &str = "zenoh_transport::unicast::universal::rx";

    /// One test, so that no other thread of this binary logs through a counting layer
    /// while it counts (the counters are the process's; only this test installs the
    /// layer, and only on its own thread).
    #[test]
    fn the_layer_counts_each_line_in_its_module_and_level_only() {
        use tracing_subscriber::layer::SubscriberExt;
        let subscriber = tracing_subscriber::registry().with(layer());
        let before = (dropped_for_size(), handshakes_timed_out(), links_refused());
        tracing::subscriber::with_default(subscriber, || {
            // Counted: the line whole, and the line written in pieces (the layer
            // matches the prefix across the formatter's writes).
            tracing::trace!(target: RX, "{}",
                "Defragmentation buffer full: 73400320 bytes. Capacity: 67108864.");
            tracing::trace!(target: RX, "{}{}{}", "Defrag", "mentation buffer full", ": 1 bytes");
            // Not counted: other lines of the module, a prefix of the line, the line in
            // another module or at another level.
            tracing::trace!(target: RX, "Defragmentation SN error: expected SN 3, received 4");
            tracing::trace!(target: RX, "Defrag");
            tracing::trace!(target: RX, "Transport: x. Defragmentation error.");
            tracing::trace!(target: "elsewhere", "Defragmentation buffer full: 1 bytes.");
            tracing::debug!(target: RX, "Defragmentation buffer full: 1 bytes.");
            for _ in 0..2 {
                tracing::debug!(target: "zenoh_transport::unicast::manager",
                    "Failed to accept link before deadline ({}ms)", 2000);
            }
            tracing::trace!(target: "zenoh_transport::unicast::manager",
                "Failed to accept link before deadline (2000ms)");
            tracing::trace!(target: "zenoh_transport::unicast::manager",
                "Closing link for preventing potential DoS: {}", "tcp/127.0.0.1:1");
            tracing::trace!(target: "zenoh_transport::unicast::manager",
                "Accepting link... {}", "tcp/127.0.0.1:1");
        });
        assert_eq!(dropped_for_size() - before.0, 2);
        assert_eq!(handshakes_timed_out() - before.1, 2);
        assert_eq!(links_refused() - before.2, 1);
    }
}

mod inbox {
    use sinsbench_bus::inbox::*;
    use std::time::Duration;
    use std::time::Instant;

    fn msg(k: u8) -> Vec<u8> {
        vec![k]
    }

    #[test]
    fn a_full_inbox_holds_the_sender_until_it_is_emptied_and_loses_nothing() {
        let inbox = TruthInbox::new(100, Duration::from_secs(60));
        for k in 0..100 {
            inbox.push(msg(k), None);
        }
        // One more, from another thread (a Zenoh callback): it waits for room (the
        // bound is a minute, so only the take below can release it), and whether it
        // came before the take or after, nothing is lost.
        let other = inbox.clone();
        let sender = std::thread::spawn(move || other.push(msg(255), None));
        let (first, dropped) = inbox.take();
        sender.join().unwrap();
        assert_eq!((first.len(), dropped), (100, 0));
        let (second, dropped) = inbox.take();
        assert_eq!((second, dropped), (vec![(msg(255), None)], 0));
    }

    #[test]
    fn an_inbox_holds_at_most_its_bytes_but_always_one_message() {
        let inbox = TruthInbox::new(100, Duration::from_millis(20));
        inbox.push(vec![0; MAX_INBOX_BYTES + 1], None);
        inbox.push(vec![1], None);
        let (kept, dropped) = inbox.take();
        assert_eq!((kept.len(), dropped), (1, 1));
        inbox.push(vec![0; MAX_INBOX_BYTES / 2], None);
        inbox.push(vec![0; MAX_INBOX_BYTES / 2], None);
        inbox.push(vec![2], None);
        assert_eq!(inbox.take().1, 1);
    }

    #[test]
    fn a_stalled_or_closed_inbox_drops_and_counts_without_waiting_again() {
        let wait = Duration::from_millis(50);
        let inbox = TruthInbox::new(10, wait);
        for k in 0..10 {
            inbox.push(msg(k), None);
        }
        // Nobody empties it: the first extra message waits `wait` (the lower bound is
        // checked; the later ones do not wait, or 100 of them would take 5 s), and
        // all are counted.
        let t0 = Instant::now();
        for k in 0..100 {
            inbox.push(msg(k), None);
        }
        assert!(t0.elapsed() >= wait);
        let (kept, dropped) = inbox.take();
        assert_eq!((kept.len(), dropped), (10, 100));
        // Emptied: it waits again when full; closed: never.
        for k in 0..10 {
            inbox.push(msg(k), None);
        }
        inbox.close();
        inbox.push(msg(0), None);
        assert_eq!(inbox.take().1, 1);
    }
}

mod session {
    use sinsbench_bus::session::*;

    fn args() -> BusArgs {
        BusArgs {
            auth_key: None,
            connect: vec![],
            listen: vec![],
            zenoh_config: None,
            mode: "peer".into(),
            prefix: "sinsbench".into(),
            run_id: "default".into(),
        }
    }

    #[test]
    fn sessions_refuse_messages_larger_than_64_mib() {
        let c = args().zenoh_config().unwrap();
        assert_eq!(
            c.get_json("transport/link/rx/max_message_size").unwrap(),
            (64u64 << 20).to_string()
        );
        // A slow subscriber is waited for, not cut off after Zenoh's 5 s.
        assert_eq!(
            c.get_json("transport/link/tx/queue/congestion_control/block/wait_before_close")
                .unwrap(),
            BLOCK_BEFORE_CLOSE_US.to_string()
        );
        // A paced stream's window: half of 16 batches of 64 KiB.
        assert_eq!(
            c.get_json("transport/link/tx/queue/size/data").unwrap(),
            DATA_QUEUE_BATCHES.to_string()
        );
        assert_eq!(args().flow_window_bytes().unwrap(), 16 * 65_535 / 2);
        // Idle connections are dropped after 2 s, and cannot fill the accept slots.
        assert_eq!(
            c.get_json("transport/unicast/accept_timeout").unwrap(),
            ACCEPT_TIMEOUT_MS.to_string()
        );
        assert_eq!(
            c.get_json("transport/unicast/accept_pending").unwrap(),
            ACCEPT_PENDING.to_string()
        );
        // A session opens without Zenoh's half-second wait for its peers.
        assert_eq!(
            c.get_json("scouting/delay").unwrap(),
            STARTUP_WAIT_MS.to_string()
        );
        // A config file's own value is kept.
        let dir = std::env::temp_dir().join(format!("sinsbench-bus-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("z.json5");
        std::fs::write(
            &f,
            "{ transport: { link: { rx: { max_message_size: 1048576 } } } }",
        )
        .unwrap();
        let mut a = args();
        a.zenoh_config = Some(f);
        let c = a.zenoh_config().unwrap();
        assert_eq!(
            c.get_json("transport/link/rx/max_message_size").unwrap(),
            "1048576"
        );
    }

    #[test]
    fn a_config_naming_a_file_that_cannot_be_read_is_refused_with_the_key_and_the_path() {
        let dir = std::env::temp_dir().join(format!("sinsbench-bus-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let missing = dir.join("router.key");
        let f = dir.join("router.json5");
        std::fs::write(
            &f,
            format!(
                "{{ mode: \"router\", transport: {{ link: {{ tls: {{ listen_private_key: {:?} }} }} }} }}",
                missing.display().to_string()
            ),
        )
        .unwrap();
        let mut a = args();
        a.zenoh_config = Some(f.clone());
        let e = a.zenoh_config().unwrap_err().to_string();
        assert!(
            e.contains("transport/link/tls/listen_private_key")
                && e.contains(&missing.display().to_string()),
            "{e}"
        );
        // Once the file is there, the same config loads.
        std::fs::write(&missing, "key").unwrap();
        a.zenoh_config().unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

mod log_filter {
    use sinsbench_bus::log_filter;

    #[test]
    fn the_gossip_warning_is_quiet_unless_zenoh_is_asked_for() {
        assert_eq!(
            log_filter(None).to_string(),
            "zenoh::net::runtime::orchestrator=error,zenoh::net::routing::hat::peer=error,warn"
        );
        assert_eq!(
            log_filter(Some("info")).to_string(),
            "zenoh::net::runtime::orchestrator=error,zenoh::net::routing::hat::peer=error,info"
        );
        assert_eq!(log_filter(Some("zenoh=debug")).to_string(), "zenoh=debug");
    }
}
