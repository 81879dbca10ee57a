//! The messages waiting for the broker, bounded: while the broker is away (or slower than the
//! estimates) the oldest `DIST` goes first, then the oldest `STATUS`; retained state (`PAIR`,
//! `DEVICE`) is kept, except a state that a newer one of the same topic supersedes.

use std::collections::VecDeque;

use super::topics::{Kind, Message};

#[derive(Debug)]
pub struct Outbox {
    items: VecDeque<Message>,
    bound: usize,
    dropped_total: u64,
    dropped_unreported: u64,
}

impl Outbox {
    pub fn new(bound: usize) -> Outbox {
        Outbox {
            items: VecDeque::new(),
            bound: bound.max(1),
            dropped_total: 0,
            dropped_unreported: 0,
        }
    }

    /// Queues `m` last, dropping what the bound requires.
    pub fn push(&mut self, m: Message) {
        self.items.push_back(m);
        self.enforce_bound();
    }

    /// Puts back, first and in their order, messages the MQTT client had taken but not
    /// delivered when the connection broke.
    pub fn requeue_front(&mut self, ms: Vec<Message>) {
        for m in ms.into_iter().rev() {
            self.items.push_front(m);
        }
        self.enforce_bound();
    }

    pub fn pop_front(&mut self) -> Option<Message> {
        self.items.pop_front()
    }

    /// Back at the front, e.g. when the MQTT client's channel was full.
    pub fn unpop(&mut self, m: Message) {
        self.items.push_front(m);
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Whether a queued message will set `topic` (so an older retained value need not be sent).
    pub fn has_topic(&self, topic: &str) -> bool {
        self.items.iter().any(|m| m.topic == topic)
    }

    /// Messages dropped since the bridge started.
    pub fn dropped_total(&self) -> u64 {
        self.dropped_total
    }

    /// Messages dropped since the last call (what to report once the broker is back).
    pub fn take_dropped(&mut self) -> u64 {
        std::mem::take(&mut self.dropped_unreported)
    }

    fn enforce_bound(&mut self) {
        while self.items.len() > self.bound {
            let victim = self
                .oldest(Kind::Dist)
                .or_else(|| self.oldest(Kind::Notice))
                .or_else(|| self.oldest_superseded_state());
            let Some(i) = victim else {
                // Only distinct retained states left: keeping them all beats the bound.
                break;
            };
            self.items.remove(i);
            self.dropped_total += 1;
            self.dropped_unreported += 1;
        }
    }

    fn oldest(&self, kind: Kind) -> Option<usize> {
        self.items.iter().position(|m| m.kind() == kind)
    }

    fn oldest_superseded_state(&self) -> Option<usize> {
        (0..self.items.len()).find(|&i| {
            let t = &self.items[i].topic;
            self.items.iter().skip(i + 1).any(|m| &m.topic == t)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rumqttc::QoS;

    fn msg(topic: &str, n: u32) -> Message {
        Message {
            topic: topic.into(),
            payload: n.to_string().into_bytes(),
            qos: QoS::AtMostOnce,
            retain: false,
        }
    }

    fn payloads(o: &mut Outbox) -> Vec<String> {
        std::iter::from_fn(|| o.pop_front())
            .map(|m| format!("{}={}", m.topic, String::from_utf8(m.payload).unwrap()))
            .collect()
    }

    #[test]
    fn oldest_dist_goes_first_and_state_stays() {
        let mut o = Outbox::new(3);
        o.push(msg("p/r/a/dist", 1));
        o.push(msg("p/r/a/state", 2));
        o.push(msg("p/r/a/dist", 3));
        o.push(msg("p/r/notice", 4));
        o.push(msg("p/r/a/dist", 5));
        assert_eq!(o.len(), 3);
        assert_eq!(o.dropped_total(), 2);
        assert_eq!(o.take_dropped(), 2);
        assert_eq!(o.take_dropped(), 0);
        assert_eq!(
            payloads(&mut o),
            ["p/r/a/state=2", "p/r/notice=4", "p/r/a/dist=5"]
        );
    }

    #[test]
    fn notices_go_when_no_dist_is_left_then_superseded_states() {
        let mut o = Outbox::new(2);
        o.push(msg("p/r/notice", 1));
        o.push(msg("p/r/a/state", 2));
        o.push(msg("p/r/a/state", 3));
        assert_eq!(payloads(&mut o), ["p/r/a/state=2", "p/r/a/state=3"]);
        let mut o = Outbox::new(2);
        o.push(msg("p/r/a/state", 1));
        o.push(msg("p/r/b/state", 2));
        o.push(msg("p/r/a/state", 3));
        assert_eq!(payloads(&mut o), ["p/r/b/state=2", "p/r/a/state=3"]);
        // Distinct states are all kept, past the bound.
        let mut o = Outbox::new(1);
        o.push(msg("p/r/a/state", 1));
        o.push(msg("p/r/device", 2));
        assert_eq!((o.len(), o.dropped_total()), (2, 0));
    }

    #[test]
    fn requeued_messages_come_first_in_their_order() {
        let mut o = Outbox::new(10);
        o.push(msg("p/r/a/dist", 3));
        o.requeue_front(vec![msg("p/r/a/dist", 1), msg("p/r/a/dist", 2)]);
        assert!(o.has_topic("p/r/a/dist") && !o.has_topic("p/r/b/dist"));
        assert_eq!(
            payloads(&mut o),
            ["p/r/a/dist=1", "p/r/a/dist=2", "p/r/a/dist=3"]
        );
    }
}
