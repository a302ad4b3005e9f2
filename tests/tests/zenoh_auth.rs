//! Our Zenoh build enforces user/password authentication: with the
//! `auth_usrpwd` feature compiled out, zenoh ignores a usrpwd config and accepts any
//! password, so this test guards the feature list in the workspace Cargo.toml.

use sinsbench_tests::{free_port, temp_dir};
use std::time::Duration;

fn router_config(port: u16, dict: &std::path::Path) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"router\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5(
        "transport/auth/usrpwd",
        &format!(
            "{{ user: \"router\", password: \"router-secret\", dictionary_file: {:?} }}",
            dict.display().to_string()
        ),
    )
    .unwrap();
    c
}

fn client_config(port: u16, user: &str, password: &str) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5(
        "transport/auth/usrpwd",
        &format!("{{ user: {user:?}, password: {password:?} }}"),
    )
    .unwrap();
    c
}

#[test]
fn a_wrong_password_is_refused_and_the_right_one_accepted() {
    let dir = temp_dir("zenoh-auth");
    let dict = dir.join("credentials.txt");
    std::fs::write(&dict, "imu-emu:imu-secret\nnav-client:nav-secret\n").unwrap();
    let port = free_port();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let router = zenoh::open(router_config(port, &dict))
            .await
            .expect("router");
        // The right password: a session opens and data flows through the router.
        let good = tokio::time::timeout(
            Duration::from_secs(10),
            zenoh::open(client_config(port, "nav-client", "nav-secret")),
        )
        .await
        .expect("bounded")
        .expect("the right password must be accepted");
        let sub = router.declare_subscriber("auth/test").await.unwrap();
        tokio::time::sleep(Duration::from_millis(200)).await;
        good.put("auth/test", "hello").await.unwrap();
        let got = tokio::time::timeout(Duration::from_secs(5), sub.recv_async())
            .await
            .expect("sample within 5 s")
            .unwrap();
        assert_eq!(got.payload().to_bytes().as_ref(), b"hello");
        // A wrong password: the client cannot open a session (a client gives up when
        // no endpoint accepts it). Bounded: 20 s.
        let bad = tokio::time::timeout(
            Duration::from_secs(20),
            zenoh::open(client_config(port, "nav-client", "wrong")),
        )
        .await
        .expect("bounded");
        assert!(bad.is_err(), "a wrong password was accepted");
        // An unknown user likewise.
        let bad = tokio::time::timeout(
            Duration::from_secs(20),
            zenoh::open(client_config(port, "intruder", "nav-secret")),
        )
        .await
        .expect("bounded");
        assert!(bad.is_err(), "an unknown user was accepted");
        good.close().await.unwrap();
        router.close().await.unwrap();
    });
}
