use super::*;

#[test]
fn frames_are_opcode_subscription_time_and_json() {
    let Message::Binary(b) = data_frame(7, 0x0102_0304_0506_0708, b"{}") else {
        panic!("binary")
    };
    assert_eq!(b[0], 1);
    assert_eq!(&b[1..5], &7u32.to_le_bytes());
    assert_eq!(&b[5..13], &0x0102_0304_0506_0708u64.to_le_bytes());
    assert_eq!(&b[13..], b"{}");
    let [info, ads] = hello();
    assert_eq!(info["op"], "serverInfo");
    let channels = ads["channels"].as_array().unwrap();
    assert_eq!(channels.len(), topics().len());
    assert_eq!(channels[0]["id"], 1);
    assert_eq!(channels[0]["topic"], "/telemetry");
}
