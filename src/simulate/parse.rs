//! The `simulate` command's own arguments: seeds, areas, initial states.

use super::{InitialState, SimulateError};

/// Parses `--seeds`: a count K (seeds 1..=K), a list `3,7,9`, or a range
/// `10..20` (half-open) / `10..=20`.
pub fn parse_seeds(s: &str) -> Result<Vec<u64>, String> {
    let bad = || format!("{s:?} is not a seed count (e.g. 20), list (1,5,9) or range (10..20)");
    let num = |x: &str| x.trim().parse::<u64>().map_err(|_| bad());
    let seeds: Vec<u64> = if let Some((a, b)) = s.split_once("..=") {
        (num(a)?..=num(b)?).collect()
    } else if let Some((a, b)) = s.split_once("..") {
        (num(a)?..num(b)?).collect()
    } else if s.contains(',') {
        s.split(',').map(num).collect::<Result<_, _>>()?
    } else {
        let k = num(s)?;
        (1..=k).collect()
    };
    if seeds.is_empty() {
        return Err(format!("{s:?} selects no seed"));
    }
    if seeds.len() > 100_000 {
        return Err(format!(
            "{s:?} selects {} seeds; at most 100000",
            seeds.len()
        ));
    }
    Ok(seeds)
}

/// Parses `--area INITIAL:FINAL`, each a side (`30`) or `WxH` (`30x20`).
pub fn parse_area(s: &str) -> Result<(crate::planner::Extent, crate::planner::Extent), String> {
    use crate::planner::Extent;
    let one = |x: &str| -> Result<Extent, String> {
        let num = |v: &str| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|f| f.is_finite() && *f > 0.0)
                .ok_or_else(|| format!("{s:?}: {v:?} is not a positive length in metres"))
        };
        match x.split_once('x') {
            Some((w, h)) => Ok(Extent {
                w: num(w)?,
                h: num(h)?,
            }),
            None => Ok(Extent::square(num(x)?)),
        }
    };
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?} is not INITIAL:FINAL, e.g. 30:50 or 30x20:50x40"))?;
    Ok((one(a)?, one(b)?))
}

/// Reads an `--init` file: a JSON list of `{x, y, vx, vy}`.
pub fn parse_init(text: &str) -> Result<Vec<InitialState>, SimulateError> {
    let v: Vec<InitialState> =
        serde_json::from_str(text).map_err(|e| SimulateError::Init(e.to_string()))?;
    if v.is_empty() {
        return Err(SimulateError::Init("the list is empty".into()));
    }
    for (k, s) in v.iter().enumerate() {
        if ![s.x, s.y, s.vx, s.vy].iter().all(|f| f.is_finite()) {
            return Err(SimulateError::Init(format!(
                "entry {k} has a non-finite number"
            )));
        }
    }
    Ok(v)
}
