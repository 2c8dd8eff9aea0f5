//! Input mutation: byte-level for any input, structural for JSON.

use serde_json::Value;

/// splitmix64: small, fast, and reproducible from a seed.
#[derive(Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    pub fn chance(&mut self, one_in: u64) -> bool {
        self.next() % one_in == 0
    }
}

/// Integers at the edges where code tends to break: zero, one, sign and width boundaries.
const INTERESTING: &[i64] = &[
    0,
    1,
    2,
    3,
    -1,
    -2,
    7,
    8,
    16,
    255,
    256,
    65_535,
    65_536,
    1 << 20,
    (1 << 31) - 1,
    1 << 31,
    (1 << 32) - 1,
    1 << 32,
    1 << 53,
    i64::MAX,
    i64::MIN,
];

/// Floats at the edges: tiny, huge, overflowing f32, negative zero.
const INTERESTING_F: &[f64] = &[0.0, -0.0, 0.5, 1e-45, 1e-30, 3.4e38, 1e39, -1e39, 1e300, -1.0, 6.283_185_307, 1.570_796_326_8];

/// One mutation of `base` (sometimes several stacked), using `other` for splices.
pub fn mutate(rng: &mut Rng, base: &[u8], other: &[u8], json: bool) -> Vec<u8> {
    let mut out = if json && rng.below(4) != 0 {
        match (serde_json::from_slice::<Value>(base), serde_json::from_slice::<Value>(other)) {
            (Ok(mut v), o) => {
                let rounds = 1 + rng.below(4);
                for _ in 0..rounds {
                    mutate_json(rng, &mut v, o.as_ref().ok());
                }
                serde_json::to_vec(&v).unwrap_or_else(|_| base.to_vec())
            }
            _ => mutate_bytes(rng, base, other),
        }
    } else {
        let mut b = base.to_vec();
        for _ in 0..1 + rng.below(3) {
            b = mutate_bytes(rng, &b, other);
        }
        b
    };
    out.truncate(crate::MAX_INPUT);
    out
}

fn mutate_bytes(rng: &mut Rng, base: &[u8], other: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    if b.is_empty() {
        b.push(rng.next() as u8);
        return b;
    }
    let i = rng.below(b.len());
    match rng.below(8) {
        0 => b[i] ^= 1 << rng.below(8),
        1 => b[i] = rng.next() as u8,
        2 => {
            // An interesting integer, little-endian, over 1, 2, 4 or 8 bytes.
            let v = INTERESTING[rng.below(INTERESTING.len())];
            let w = [1, 2, 4, 8][rng.below(4)];
            for (k, byte) in v.to_le_bytes().iter().take(w).enumerate() {
                if i + k < b.len() {
                    b[i + k] = *byte;
                }
            }
        }
        3 => {
            let end = (i + 1 + rng.below(64)).min(b.len());
            b.drain(i..end);
        }
        4 => {
            // Repeat a range: amplification in the small.
            let end = (i + 1 + rng.below(64)).min(b.len());
            let piece = b[i..end].to_vec();
            for _ in 0..1 + rng.below(8) {
                b.splice(i..i, piece.iter().copied());
            }
        }
        5 if !other.is_empty() => {
            let j = rng.below(other.len());
            let end = (j + 1 + rng.below(256)).min(other.len());
            b.splice(i..i, other[j..end].iter().copied());
        }
        6 => b.truncate(i),
        _ => {
            // Replace an ASCII digit run by an interesting number.
            if b[i].is_ascii_digit() {
                let mut e = i;
                while e < b.len() && b[e].is_ascii_digit() {
                    e += 1;
                }
                let n = INTERESTING[rng.below(INTERESTING.len())].to_string();
                b.splice(i..e, n.bytes());
            } else {
                const PUNCT: &[u8] = b"{}[],:\"0-e.";
                b.insert(i, PUNCT[rng.below(PUNCT.len())]);
            }
        }
    }
    b
}

/// Counts the values in a JSON tree.
fn size(v: &Value) -> usize {
    1 + match v {
        Value::Array(a) => a.iter().map(size).sum(),
        Value::Object(o) => o.values().map(size).sum(),
        _ => 0,
    }
}

/// The `n`th value of a JSON tree in pre-order (n < size(v)).
fn nth_mut(v: &mut Value, n: usize) -> &mut Value {
    if n == 0 {
        return v;
    }
    let mut n = n - 1;
    let children: Box<dyn Iterator<Item = &mut Value>> = match v {
        Value::Array(a) => Box::new(a.iter_mut()),
        Value::Object(o) => Box::new(o.values_mut()),
        _ => unreachable!("n < size(v) for a leaf means n == 0"),
    };
    for c in children {
        let s = size(c);
        if n < s {
            return nth_mut(c, n);
        }
        n -= s;
    }
    unreachable!("n < size(v)")
}

fn pick<'a>(rng: &mut Rng, v: &'a mut Value) -> &'a mut Value {
    let n = rng.below(size(v));
    nth_mut(v, n)
}

fn pick_ref<'a>(rng: &mut Rng, v: &'a Value) -> &'a Value {
    let mut all = Vec::new();
    fn walk<'a>(v: &'a Value, out: &mut Vec<&'a Value>) {
        out.push(v);
        match v {
            Value::Array(a) => a.iter().for_each(|c| walk(c, out)),
            Value::Object(o) => o.values().for_each(|c| walk(c, out)),
            _ => {}
        }
    }
    walk(v, &mut all);
    all[rng.below(all.len())]
}

fn mutate_json(rng: &mut Rng, v: &mut Value, other: Option<&Value>) {
    let donor = other.map(|o| pick_ref(rng, o).clone());
    let t = pick(rng, v);
    match t {
        Value::Number(_) => {
            *t = if rng.chance(2) {
                Value::from(INTERESTING[rng.below(INTERESTING.len())])
            } else {
                serde_json::Number::from_f64(INTERESTING_F[rng.below(INTERESTING_F.len())]).map(Value::Number).unwrap_or(Value::Null)
            }
        }
        Value::Array(a) if !a.is_empty() => match rng.below(4) {
            0 => {
                let k = rng.below(a.len());
                let e = a[k].clone();
                for _ in 0..1 + rng.below(4) {
                    a.push(e.clone());
                }
            }
            1 => {
                a.remove(rng.below(a.len()));
            }
            2 => a.reverse(),
            _ => {
                let k = rng.below(a.len());
                a[k] = donor.unwrap_or(Value::Null);
            }
        },
        Value::Object(o) if !o.is_empty() => {
            let keys: Vec<String> = o.keys().cloned().collect();
            let k = &keys[rng.below(keys.len())];
            match rng.below(3) {
                0 => {
                    o.remove(k);
                }
                1 => {
                    if let Some(d) = donor {
                        o.insert(k.clone(), d);
                    }
                }
                _ => {
                    let k2 = &keys[rng.below(keys.len())];
                    if let Some(x) = o.get(k2).cloned() {
                        o.insert(k.clone(), x);
                    }
                }
            }
        }
        Value::String(s) => match rng.below(3) {
            0 => s.clear(),
            1 => *s = s.repeat(1 + rng.below(3)),
            _ => *t = Value::from(INTERESTING[rng.below(INTERESTING.len())]),
        },
        Value::Bool(b) => *b = !*b,
        _ => {
            if let Some(d) = donor {
                *t = d;
            }
        }
    }
}
