//! A fixed-size bit set over the grid's cells, and scans over its words.

/// A fixed-size set of bits, 64 a word.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Bitset {
    words: Vec<u64>,
    len: usize,
}

impl Bitset {
    /// A bitset from its words (extra high bits are cleared).
    pub fn from_words(mut words: Vec<u64>, len: usize) -> Option<Self> {
        if words.len() != len.div_ceil(64) {
            return None;
        }
        if len % 64 != 0
            && let Some(last) = words.last_mut()
        {
            *last &= (1u64 << (len % 64)) - 1;
        }
        Some(Bitset { words, len })
    }

    pub fn new(len: usize) -> Self {
        Bitset {
            words: vec![0; len.div_ceil(64)],
            len,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn words(&self) -> &[u64] {
        &self.words
    }

    pub fn words_mut(&mut self) -> &mut [u64] {
        &mut self.words
    }

    pub fn get(&self, i: usize) -> bool {
        self.words[i / 64] >> (i % 64) & 1 == 1
    }

    pub fn set(&mut self, i: usize) {
        self.words[i / 64] |= 1 << (i % 64);
    }

    pub fn clear(&mut self, i: usize) {
        self.words[i / 64] &= !(1 << (i % 64));
    }

    pub fn count_ones(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Sets bits `a..=b`; returns how many were newly set.
    pub fn set_range(&mut self, a: usize, b: usize) -> usize {
        let mut added = 0;
        for_range_words(a, b, |w, mask| {
            added += (mask & !self.words[w]).count_ones() as usize;
            self.words[w] |= mask;
        });
        added
    }
}

/// Calls `f(word, mask)` for every word touched by bit range `a..=b`, with the
/// mask of the bits of the range in that word.
#[inline]
pub fn for_range_words(a: usize, b: usize, mut f: impl FnMut(usize, u64)) {
    if a > b {
        return;
    }
    let (wa, wb) = (a / 64, b / 64);
    for w in wa..=wb {
        let lo = if w == wa { a % 64 } else { 0 };
        let hi = if w == wb { b % 64 } else { 63 };
        let mask = (u64::MAX >> (63 - hi)) & (u64::MAX << lo);
        f(w, mask);
    }
}

/// The lowest bit index in `a..=b` set in `yes` and clear in `no`.
#[inline]
pub fn next_candidate(yes: &[u64], no: &[u64], a: usize, b: usize) -> Option<usize> {
    next_candidate_in(yes, no, a, b, u64::MAX)
}

/// [`next_candidate`] among the bits of `pick` in each word (e.g. every
/// other bit).
#[inline]
pub fn next_candidate_in(yes: &[u64], no: &[u64], a: usize, b: usize, pick: u64) -> Option<usize> {
    if a > b {
        return None;
    }
    let (wa, wb) = (a / 64, b / 64);
    for w in wa..=wb {
        let lo = if w == wa { a % 64 } else { 0 };
        let hi = if w == wb { b % 64 } else { 63 };
        let mask = (u64::MAX >> (63 - hi)) & (u64::MAX << lo) & pick;
        let bits = yes[w] & !no[w] & mask;
        if bits != 0 {
            return Some(w * 64 + bits.trailing_zeros() as usize);
        }
    }
    None
}

/// The highest bit index in `a..=b` set in `yes` and clear in `no`.
#[inline]
pub fn prev_candidate(yes: &[u64], no: &[u64], a: usize, b: usize) -> Option<usize> {
    prev_candidate_in(yes, no, a, b, u64::MAX)
}

/// [`prev_candidate`] among the bits of `pick` in each word.
#[inline]
pub fn prev_candidate_in(yes: &[u64], no: &[u64], a: usize, b: usize, pick: u64) -> Option<usize> {
    if a > b {
        return None;
    }
    let (wa, wb) = (a / 64, b / 64);
    for w in (wa..=wb).rev() {
        let lo = if w == wa { a % 64 } else { 0 };
        let hi = if w == wb { b % 64 } else { 63 };
        let mask = (u64::MAX >> (63 - hi)) & (u64::MAX << lo) & pick;
        let bits = yes[w] & !no[w] & mask;
        if bits != 0 {
            return Some(w * 64 + 63 - bits.leading_zeros() as usize);
        }
    }
    None
}
