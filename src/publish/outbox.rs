//! A sensor's bounded outgoing queue: the detector side pushes and never waits; a full
//! queue drops its oldest message to make room (counted), so a broker that is down or
//! slow costs memory up to the bound and never time on the detector's path.

use super::config::TopicKind;
use rumqttc::QoS;
use std::collections::VecDeque;
use std::sync::Mutex;
use tokio::sync::Notify;

/// One message for the broker.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// Which topic of the sensor.
    pub kind: TopicKind,
    /// The full topic.
    pub topic: String,
    /// JSON.
    pub payload: Vec<u8>,
    /// QoS 0 (objects) or 1.
    pub qos: QoS,
    /// Retained (zones, status).
    pub retain: bool,
    /// An `objects` message's capture time, ms since the Unix epoch (its rotation's last
    /// packet): `cyolo_mqtt_objects_delay_seconds` is timed from it.
    pub captured_unix_ms: Option<u64>,
}

#[derive(Debug, Default)]
struct Inner {
    queue: VecDeque<Message>,
    closed: bool,
}

/// The queue.
#[derive(Debug)]
pub struct Outbox {
    inner: Mutex<Inner>,
    bound: usize,
    ready: Notify,
}

impl Outbox {
    /// An empty queue of at most `bound` (≥ 1) messages.
    pub fn new(bound: usize) -> Self {
        Outbox {
            inner: Mutex::default(),
            bound: bound.max(1),
            ready: Notify::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues `m`; the message dropped to make room, if the queue was full. After
    /// [`close`](Self::close) `m` itself comes back.
    pub fn push(&self, m: Message) -> Option<Message> {
        let dropped = {
            let mut inner = self.lock();
            if inner.closed {
                return Some(m);
            }
            let dropped = if inner.queue.len() >= self.bound {
                inner.queue.pop_front()
            } else {
                None
            };
            inner.queue.push_back(m);
            dropped
        };
        self.ready.notify_one();
        dropped
    }

    /// Puts `m` back at the front (it could not be sent), unless that would exceed the
    /// bound: then `m` comes back as dropped.
    pub fn push_front(&self, m: Message) -> Option<Message> {
        let mut inner = self.lock();
        if inner.queue.len() >= self.bound {
            return Some(m);
        }
        inner.queue.push_front(m);
        drop(inner);
        self.ready.notify_one();
        None
    }

    /// Waits for the oldest message; `None` once closed and empty.
    pub async fn pop(&self) -> Option<Message> {
        loop {
            let notified = self.ready.notified();
            {
                let mut inner = self.lock();
                if let Some(m) = inner.queue.pop_front() {
                    return Some(m);
                }
                if inner.closed {
                    return None;
                }
            }
            notified.await;
        }
    }

    /// No more pushes: [`pop`](Self::pop) returns what is left, then `None`.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_waiters();
        self.ready.notify_one();
    }

    /// Empties the queue; how many messages it held.
    pub fn clear(&self) -> usize {
        let mut inner = self.lock();
        let n = inner.queue.len();
        inner.queue.clear();
        n
    }

    /// The bound.
    pub fn bound(&self) -> usize {
        self.bound
    }

    /// Messages waiting.
    pub fn len(&self) -> usize {
        self.lock().queue.len()
    }

    /// Whether none is waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(i: u8) -> Message {
        Message {
            kind: TopicKind::Objects,
            topic: "t".into(),
            payload: vec![i],
            qos: QoS::AtMostOnce,
            retain: false,
            captured_unix_ms: None,
        }
    }

    #[tokio::test]
    async fn a_full_queue_drops_its_oldest_and_keeps_the_bound() {
        let q = Outbox::new(3);
        for i in 0..3 {
            assert_eq!(q.push(msg(i)), None);
        }
        assert_eq!(q.push(msg(3)).unwrap().payload, [0]);
        assert_eq!(q.len(), 3);
        assert_eq!(q.push_front(msg(9)).unwrap().payload, [9]);
        assert_eq!(q.pop().await.unwrap().payload, [1]);
        assert_eq!(q.push_front(msg(1)), None);
        q.close();
        assert_eq!(q.push(msg(4)).unwrap().payload, [4]);
        let mut left = Vec::new();
        while let Some(m) = q.pop().await {
            left.push(m.payload[0]);
        }
        assert_eq!(left, [1, 2, 3]);
    }

    /// Polls `fut` once, no clock involved: whether it is still pending.
    async fn pending_once<F: std::future::Future>(mut fut: std::pin::Pin<&mut F>) -> bool {
        std::future::poll_fn(|cx| std::task::Poll::Ready(fut.as_mut().poll(cx).is_pending())).await
    }

    #[tokio::test]
    async fn pop_waits_for_a_push_and_ends_after_close() {
        let q = Outbox::new(2);
        let pop = q.pop();
        tokio::pin!(pop);
        assert!(
            pending_once(pop.as_mut()).await,
            "popped from an empty queue"
        );
        q.push(msg(5));
        assert_eq!(pop.await.unwrap().payload, [5]);
        let pop = q.pop();
        tokio::pin!(pop);
        assert!(pending_once(pop.as_mut()).await);
        q.close();
        assert_eq!(pop.await, None);
    }
}
