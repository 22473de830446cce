//! Putting a log's messages into log-time order with bounded memory: the messages of an
//! MCAP chunk are sorted together, and a bounded window of messages waits for later ones.

use std::collections::VecDeque;

/// Something with a log time, and the bytes it holds.
pub(crate) trait Timed {
    fn time(&self) -> u64;
    /// The heap and inline bytes the item holds while it waits (for the byte budget).
    fn bytes(&self) -> usize {
        std::mem::size_of_val(self)
    }
}

/// Puts items into log-time order within a bounded window.
///
/// Items of a chunk are sorted together; they are released once a later chunk shows a
/// message at or after their time (chunks are assumed to start no earlier than the chunk
/// before them starts), or when more than `window` items wait. Ties keep file order.
/// An item that still comes out earlier than one already released is counted in
/// `out_of_order` and released anyway.
pub(crate) struct Reorder<T> {
    pending: VecDeque<T>,
    released: usize,
    window: usize,
    in_chunk: bool,
    /// Whether items pushed since the chunk started broke log-time order.
    disordered: bool,
    chunk_min: Option<u64>,
    last: Option<u64>,
    /// The bytes of the items waiting ([`Timed::bytes`]).
    pub held_bytes: usize,
    pub out_of_order: u64,
}

impl<T: Timed> Reorder<T> {
    pub fn new(window: usize) -> Self {
        Reorder {
            pending: VecDeque::new(),
            released: 0,
            window: window.max(1),
            in_chunk: false,
            disordered: false,
            chunk_min: None,
            last: None,
            held_bytes: 0,
            out_of_order: 0,
        }
    }

    pub fn chunk_start(&mut self) {
        self.in_chunk = true;
        self.chunk_min = None;
    }

    /// A message's time in the current chunk (decoded or not).
    pub fn saw_time(&mut self, t: u64) {
        if self.in_chunk {
            self.chunk_min = Some(self.chunk_min.map_or(t, |m| m.min(t)));
        }
    }

    pub fn push(&mut self, item: T) {
        let t = item.time();
        self.held_bytes += item.bytes();
        let in_order = self.pending.back().is_none_or(|b| b.time() <= t);
        if in_order {
            self.pending.push_back(item);
        } else if self.in_chunk {
            self.pending.push_back(item);
            self.disordered = true;
        } else {
            // Outside chunks: insert in place (after equal times, keeping file order).
            let at = self.pending.partition_point(|e| e.time() <= t);
            self.pending.insert(at.max(self.released), item);
        }
        if !self.in_chunk {
            self.cap();
        }
    }

    pub fn chunk_end(&mut self) {
        self.in_chunk = false;
        self.sort();
        if let Some(t) = self.chunk_min.take() {
            let upto = self.pending.partition_point(|e| e.time() <= t);
            self.released = self.released.max(upto);
        }
        self.cap();
    }

    pub fn finish(&mut self) {
        self.in_chunk = false;
        self.sort();
        self.released = self.pending.len();
    }

    /// Drops every item (the reader stops: over its byte budget).
    pub fn clear(&mut self) {
        self.pending = VecDeque::new();
        self.released = 0;
        self.held_bytes = 0;
    }

    fn sort(&mut self) {
        if self.disordered {
            self.disordered = false;
            let released = self.released;
            // A stable sort: equal times keep file order.
            self.pending.make_contiguous()[released..].sort_by_key(|e| e.time());
        }
    }

    fn cap(&mut self) {
        let waiting = self.pending.len() - self.released;
        if waiting > self.window {
            self.released += waiting - self.window;
        }
    }

    pub fn pop(&mut self) -> Option<T> {
        if self.released == 0 {
            return None;
        }
        let item = self.pending.pop_front()?;
        self.released -= 1;
        self.held_bytes = self.held_bytes.saturating_sub(item.bytes());
        let t = item.time();
        if self.last.is_some_and(|l| t < l) {
            self.out_of_order += 1;
        } else {
            self.last = Some(t);
        }
        Some(item)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    impl Timed for (u64, u32) {
        fn time(&self) -> u64 {
            self.0
        }
    }

    fn drain(r: &mut Reorder<(u64, u32)>, out: &mut Vec<(u64, u32)>) {
        while let Some(x) = r.pop() {
            out.push(x);
        }
    }

    #[test]
    fn chunks_overlapping_in_time_come_out_sorted() {
        let mut r = Reorder::new(1000);
        let mut out = Vec::new();
        for (i, chunk) in [[5u64, 1, 3], [4, 9, 6], [8, 10, 12]].iter().enumerate() {
            r.chunk_start();
            for (j, &t) in chunk.iter().enumerate() {
                r.saw_time(t);
                r.push((t, (i * 3 + j) as u32));
            }
            r.chunk_end();
            drain(&mut r, &mut out);
        }
        r.finish();
        drain(&mut r, &mut out);
        let times: Vec<u64> = out.iter().map(|x| x.0).collect();
        assert_eq!(times, [1, 3, 4, 5, 6, 8, 9, 10, 12]);
        assert_eq!(r.out_of_order, 0);
    }

    #[test]
    fn unchunked_messages_sort_within_the_window() {
        let mut r = Reorder::new(3);
        let mut out = Vec::new();
        for (i, t) in [0u64, 2, 1, 3, 3, 5, 4, 7, 8, 9].into_iter().enumerate() {
            r.push((t, i as u32));
            drain(&mut r, &mut out);
        }
        r.finish();
        drain(&mut r, &mut out);
        let times: Vec<u64> = out.iter().map(|x| x.0).collect();
        assert_eq!(times, [0, 1, 2, 3, 3, 4, 5, 7, 8, 9]);
        // ties keep file order
        assert_eq!(out[3].1, 3);
        assert_eq!(out[4].1, 4);
    }

    #[test]
    fn late_items_beyond_the_window_are_counted() {
        let mut r = Reorder::new(1);
        let mut out = Vec::new();
        for (i, t) in [5u64, 6, 7, 1].into_iter().enumerate() {
            r.push((t, i as u32));
            drain(&mut r, &mut out);
        }
        r.finish();
        drain(&mut r, &mut out);
        assert_eq!(out.len(), 4);
        assert_eq!(r.out_of_order, 1);
    }
}
