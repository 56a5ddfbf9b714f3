//! ROPE's two buffers (the paper's intended semantics, spec-models §6.2, not
//! the released cache with defect D7): corrected examples and unmodified
//! expert examples, each first in first out; every update batch takes
//! exactly K = ⌊r·b⌋ corrections and b − K expert examples.

use std::collections::VecDeque;

use crate::train::batch::Example;

pub struct Buffers {
    pub corrections: VecDeque<Example>,
    pub expert: VecDeque<Example>,
    /// Corrections per update batch (K) and the batch size (b).
    pub k: usize,
    pub batch: usize,
    /// The most examples each buffer holds (the oldest go first).
    pub capacity: usize,
}

impl Buffers {
    /// K = ⌊ratio · batch⌋, at least 1 and at most batch − 1 when batch > 1.
    pub fn new(batch: usize, ratio: f64, capacity: usize) -> Self {
        let k = ((ratio * batch as f64) as usize).clamp(1, batch.saturating_sub(1).max(1));
        Buffers {
            corrections: VecDeque::new(),
            expert: VecDeque::new(),
            k,
            batch,
            capacity: capacity.max(batch),
        }
    }

    fn push(buffer: &mut VecDeque<Example>, capacity: usize, items: Vec<Example>) {
        buffer.extend(items);
        while buffer.len() > capacity {
            buffer.pop_front();
        }
    }

    pub fn add_corrections(&mut self, items: Vec<Example>) {
        Self::push(&mut self.corrections, self.capacity, items);
    }

    pub fn add_expert(&mut self, items: Vec<Example>) {
        Self::push(&mut self.expert, self.capacity, items);
    }

    /// The next update batch (K corrections first, then b − K expert
    /// examples), or None until both buffers hold enough.
    pub fn take_batch(&mut self) -> Option<Vec<Example>> {
        let expert = self.batch - self.k.min(self.batch);
        if self.corrections.len() < self.k || self.expert.len() < expert {
            return None;
        }
        let mut out: Vec<Example> = self.corrections.drain(..self.k).collect();
        out.extend(self.expert.drain(..expert));
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ex(problem: usize) -> Example {
        Example {
            problem,
            state: vec![0.0; 7],
            next: vec![0.0; 7],
        }
    }

    #[test]
    fn batches_mix_exactly_k_corrections_with_expert_examples() {
        let mut b = Buffers::new(10, 0.2, 100);
        assert_eq!(b.k, 2);
        b.add_expert((0..10).map(ex).collect());
        b.add_corrections(vec![ex(100)]);
        assert!(b.take_batch().is_none(), "one correction is not enough");
        b.add_corrections(vec![ex(101), ex(102)]);
        let batch = b
            .take_batch()
            .expect("two corrections and eight expert examples");
        let problems: Vec<usize> = batch.iter().map(|e| e.problem).collect();
        assert_eq!(problems, [100, 101, 0, 1, 2, 3, 4, 5, 6, 7]);
        // Left over: one correction (kept for the next batch) and two expert examples.
        assert_eq!((b.corrections.len(), b.expert.len()), (1, 2));
        assert!(b.take_batch().is_none());
    }

    #[test]
    fn buffers_drop_their_oldest_past_capacity() {
        let mut b = Buffers::new(4, 0.5, 5);
        b.add_corrections((0..8).map(ex).collect());
        let kept: Vec<usize> = b.corrections.iter().map(|e| e.problem).collect();
        assert_eq!(kept, [3, 4, 5, 6, 7]);
        assert_eq!(Buffers::new(1, 0.2, 10).k, 1);
        assert_eq!(Buffers::new(50, 0.2, 10).k, 10);
    }
}
