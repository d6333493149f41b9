//! What the network benches share: their runtime and a server on a loopback port.

#![allow(dead_code)]

/// The 2-worker runtime the benches run on (the machine has 2 cores).
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a tokio runtime")
}

/// `tracksight serve` on flat ground with `--bridge bridge` and `--token token`, no
/// terrain model, no gamepad, on 127.0.0.1:0; send on the sender to stop it.
pub async fn server(
    bridge: &str,
    token: &str,
) -> (std::net::SocketAddr, tokio::sync::oneshot::Sender<()>) {
    let config = tracksight::config::ServeArgs {
        terrain: Some("flat".into()),
        bridge: bridge.into(),
        token: Some(token.into()),
        terrain_model: Some("off".into()),
        no_gamepad: true,
        ..Default::default()
    }
    .check()
    .expect("config");
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(tracksight::app::run(config, listener, async move {
        let _ = rx.await;
    }));
    (addr, tx)
}
