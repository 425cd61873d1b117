//! A fast coordinate hash: voxel coordinates packed into a u64 key in an open-addressing
//! table (linear probing, power-of-two capacity, multiplicative hashing).

use super::Coord;

/// Coordinates are packed with 21 bits per axis; this is the largest |c| that fits.
pub const COORD_LIMIT: i32 = (1 << 20) - 1;

#[inline]
pub fn pack(c: Coord) -> u64 {
    let f = |v: i32| ((v + (1 << 20)) as u64) & 0x1F_FFFF;
    f(c[0]) << 42 | f(c[1]) << 21 | f(c[2])
}

const EMPTY: u64 = u64::MAX;

/// Maps coordinates to row indices.
#[derive(Clone)]
pub struct CoordHash {
    keys: Vec<u64>,
    values: Vec<u32>,
    mask: usize,
    len: usize,
}

#[inline]
fn slot(key: u64, mask: usize) -> usize {
    (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 20) as usize & mask
}

impl CoordHash {
    pub fn with_capacity(n: usize) -> Self {
        let cap = (n.max(8) * 2).next_power_of_two();
        CoordHash { keys: vec![EMPTY; cap], values: vec![0; cap], mask: cap - 1, len: 0 }
    }

    /// Builds the map of `coords[i] -> i`; on duplicates the first index wins.
    pub fn from_coords(coords: &[Coord]) -> Self {
        let mut h = Self::with_capacity(coords.len());
        for (i, c) in coords.iter().enumerate() {
            h.insert(*c, i as u32);
        }
        h
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Inserts if absent; returns the index stored for `c` (the existing one if present).
    pub fn insert(&mut self, c: Coord, value: u32) -> u32 {
        if (self.len + 1) * 2 > self.keys.len() {
            self.grow();
        }
        let key = pack(c);
        let mut s = slot(key, self.mask);
        loop {
            if self.keys[s] == EMPTY {
                self.keys[s] = key;
                self.values[s] = value;
                self.len += 1;
                return value;
            }
            if self.keys[s] == key {
                return self.values[s];
            }
            s = (s + 1) & self.mask;
        }
    }

    #[inline]
    pub fn get(&self, c: Coord) -> Option<u32> {
        let key = pack(c);
        let mut s = slot(key, self.mask);
        loop {
            let k = self.keys[s];
            if k == key {
                return Some(self.values[s]);
            }
            if k == EMPTY {
                return None;
            }
            s = (s + 1) & self.mask;
        }
    }

    fn grow(&mut self) {
        let old_keys = std::mem::take(&mut self.keys);
        let old_values = std::mem::take(&mut self.values);
        let cap = old_keys.len() * 2;
        self.keys = vec![EMPTY; cap];
        self.values = vec![0; cap];
        self.mask = cap - 1;
        for (k, v) in old_keys.into_iter().zip(old_values) {
            if k != EMPTY {
                let mut s = slot(k, self.mask);
                while self.keys[s] != EMPTY {
                    s = (s + 1) & self.mask;
                }
                self.keys[s] = k;
                self.values[s] = v;
            }
        }
    }
}
