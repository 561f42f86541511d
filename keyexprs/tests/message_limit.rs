//! Every session `ZenohArgs` opens refuses to reassemble a message above
//! `MAX_MESSAGE_BYTES`: a sender cannot make a node buffer more than that for one message.
//! Two real sessions on a free loopback port, multicast scouting off.

use keyexprs::runtime::{free_port, ZenohArgs, MAX_MESSAGE_BYTES};
use std::time::Duration;

#[tokio::test(flavor = "multi_thread")]
async fn a_message_above_the_limit_is_dropped_and_one_below_it_arrives() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let router = ZenohArgs::router_on("limit", &endpoint)
        .open()
        .await
        .unwrap();
    let sender = ZenohArgs::client_of("limit", &endpoint)
        .open()
        .await
        .unwrap();
    let received = router.declare_subscriber("limit/**").await.unwrap();
    // Let the subscription reach the client before anything is put.
    tokio::time::sleep(Duration::from_millis(300)).await;

    let next = || tokio::time::timeout(Duration::from_secs(3), received.recv_async());
    let below = vec![7u8; MAX_MESSAGE_BYTES / 2];
    sender.put("limit/below", below.clone()).await.unwrap();
    let got = next()
        .await
        .expect("the message below the limit arrives")
        .unwrap();
    assert_eq!(got.payload().len(), below.len());

    sender
        .put("limit/above", vec![9u8; MAX_MESSAGE_BYTES + (1 << 20)])
        .await
        .unwrap();
    sender.put("limit/after", vec![1u8; 16]).await.unwrap();
    // The oversized message is dropped at the receiver; the next one still arrives.
    let got = next().await.expect("the session survives").unwrap();
    assert_eq!(got.key_expr().as_str(), "limit/after");
    sender.close().await.unwrap();
    router.close().await.unwrap();
}
