use super::*;

#[test]
fn all_interfaces_are_asked_on_loopback_and_chunks_are_joined() {
    assert_eq!(
        asked("0.0.0.0:8080".parse().unwrap()),
        "127.0.0.1:8080".parse().unwrap()
    );
    assert_eq!(asked("[::]:9".parse().unwrap()), "[::1]:9".parse().unwrap());
    assert_eq!(
        asked("10.0.0.2:80".parse().unwrap()),
        "10.0.0.2:80".parse().unwrap()
    );
    assert_eq!(
        unchunk(b"4\r\n{\"a\"\r\n3\r\n:1}\r\n0\r\n\r\n"),
        b"{\"a\":1}"
    );
    // Cut or lying about its sizes: what was whole, never a panic.
    assert_eq!(unchunk(b"4\r\n{\"a\"\r\nff\r\n\xc3"), b"{\"a\"");
    assert_eq!(unchunk(b"zz\r\n"), b"");
}
