//! The parameters of `fleet sweep`: `PATH=VALUES` where PATH is a dotted path into the
//! scenario file (`plant.torque_limit`, `gains.k1`, `gains.robot.0.k2`, `chaos.fault.0.rate`:
//! numbers index arrays) and VALUES a comma-separated list (`100,200,500`, `rk4,dopri5`) or a
//! range, `lin:START:STOP:N` or `log:START:STOP:N` (N points, ends included; no character a
//! shell would take). A number given
//! for an array field sets every entry (`plant.torque_limit=300` is `[300, 300]`). No I/O.

use anyhow::{Context, Result, bail};
use toml::Value;

/// One swept parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// The dotted path, as given.
    pub path: String,
    /// Its values, in order.
    pub values: Vec<Value>,
}

/// At most this many points in a sweep (a typo in a range must not start a million runs).
pub const MAX_POINTS: usize = 100_000;

impl Param {
    /// Parses `PATH=VALUES`.
    pub fn parse(s: &str) -> Result<Self> {
        let (path, values) = s.split_once('=').with_context(|| format!("--param `{s}`: expected PATH=VALUES"))?;
        let path = path.trim();
        if path.is_empty() || path.split('.').any(str::is_empty) {
            bail!("--param `{s}`: `{path}` is not a dotted path (e.g. gains.k1)");
        }
        let values = values.trim();
        let values = match range(values).with_context(|| format!("--param `{s}`"))? {
            Some(v) => v,
            None => values.split(',').map(|v| scalar(v.trim())).collect(),
        };
        if values.is_empty() || values.iter().any(|v| matches!(v, Value::String(x) if x.is_empty())) {
            bail!("--param `{s}`: an empty value");
        }
        Ok(Self { path: path.to_string(), values })
    }
}

/// `lin:A:B:N` / `log:A:B:N`, or None when `s` is not a range.
fn range(s: &str) -> Result<Option<Vec<Value>>> {
    let (kind, inner) = match (s.strip_prefix("lin:"), s.strip_prefix("log:")) {
        (Some(r), _) => ("lin", r),
        (_, Some(r)) => ("log", r),
        _ => return Ok(None),
    };
    let parts: Vec<&str> = inner.split(':').map(str::trim).collect();
    let [a, b, n] = parts[..] else { bail!("{kind}:START:STOP:N: three numbers after `{kind}:`") };
    let (a, b): (f64, f64) = (a.parse().context("START")?, b.parse().context("STOP")?);
    let n: usize = n.parse().context("N: a whole number of points")?;
    if !(a.is_finite() && b.is_finite()) || n == 0 || n > MAX_POINTS {
        bail!("{kind}:{a}:{b}:{n}: finite ends and 1..={MAX_POINTS} points");
    }
    if kind == "log" && !(a > 0.0 && b > 0.0) {
        bail!("log:{a}:{b}:{n}: both ends must be positive");
    }
    let at = |i: usize| {
        let u = if n == 1 { 0.0 } else { i as f64 / (n - 1) as f64 };
        match kind {
            "lin" => a + (b - a) * u,
            _ => (a.ln() + (b.ln() - a.ln()) * u).exp(),
        }
    };
    // Rounded to 12 significant digits, so that lin:0:1:11 gives 0.3, not 0.30000000000000004.
    Ok(Some((0..n).map(|i| Value::Float(format!("{:.12e}", at(i)).parse().unwrap_or(at(i)))).collect()))
}

/// A value as TOML: an integer, a float, a boolean, or else a string.
fn scalar(v: &str) -> Value {
    if let Ok(i) = v.parse::<i64>() {
        return Value::Integer(i);
    }
    if let Ok(f) = v.parse::<f64>() {
        return Value::Float(f);
    }
    match v {
        "true" => Value::Boolean(true),
        "false" => Value::Boolean(false),
        _ => Value::String(v.to_string()),
    }
}

/// Every combination of the parameters' values, the first parameter outermost.
pub fn grid(params: &[Param]) -> Result<Vec<Vec<Value>>> {
    let n = params.iter().try_fold(1usize, |n, p| n.checked_mul(p.values.len())).unwrap_or(usize::MAX);
    if n > MAX_POINTS {
        bail!("{n} points: a sweep runs at most {MAX_POINTS}");
    }
    let mut points = vec![Vec::new()];
    for p in params {
        points = points
            .into_iter()
            .flat_map(|prefix| {
                p.values.iter().map(move |v| {
                    let mut x = prefix.clone();
                    x.push(v.clone());
                    x
                })
            })
            .collect();
    }
    Ok(points)
}

/// Sets `path` to `value` in a scenario file's TOML: tables on the way are made if missing; a
/// number set on an array of numbers sets every entry. `as_pair` sets a number as `[v, v]`
/// where the field is absent (the caller's retry for an optional per-joint field such as
/// `plant.torque_limit`).
pub fn set(root: &mut Value, path: &str, value: &Value, as_pair: bool) -> Result<()> {
    let keys: Vec<&str> = path.split('.').collect();
    let mut at = root;
    for (depth, key) in keys.iter().enumerate() {
        let last = depth + 1 == keys.len();
        let shown = keys[..=depth].join(".");
        at = match at {
            Value::Table(t) => {
                if last {
                    let slot = t.entry(key.to_string()).or_insert(Value::Array(Vec::new()));
                    assign(slot, value, as_pair, &shown)?;
                    return Ok(());
                }
                t.entry(key.to_string()).or_insert_with(|| Value::Table(Default::default()))
            }
            Value::Array(a) => {
                let i: usize =
                    key.parse().with_context(|| format!("{shown}: `{key}` is not an index into an array"))?;
                let len = a.len();
                let slot = a.get_mut(i).with_context(|| format!("{shown}: index {i} past the {len} entries"))?;
                if last {
                    assign(slot, value, false, &shown)?;
                    return Ok(());
                }
                slot
            }
            _ => bail!("{}: not a table or an array", keys[..depth].join(".")),
        };
    }
    Ok(())
}

fn assign(slot: &mut Value, value: &Value, as_pair: bool, shown: &str) -> Result<()> {
    let number = matches!(value, Value::Integer(_) | Value::Float(_));
    let numbers = |a: &[Value]| !a.is_empty() && a.iter().all(|x| x.is_float() || x.is_integer());
    let new = match &*slot {
        // A number on an array of numbers: every entry.
        Value::Array(a) if number && numbers(a) => Value::Array(vec![as_float(value); a.len()]),
        // Absent (made empty just now): a number is the value itself, or `[v, v]` on retry.
        Value::Array(a) if a.is_empty() => {
            if as_pair && number {
                Value::Array(vec![as_float(value); 2])
            } else {
                value.clone()
            }
        }
        Value::Array(_) | Value::Table(_) => bail!("{shown}: an array or table, and `{value}` is neither"),
        // A float field given an integer stays a float (`k1=40` on a float is 40.0).
        Value::Float(_) if number => as_float(value),
        _ => value.clone(),
    };
    *slot = new;
    Ok(())
}

fn as_float(v: &Value) -> Value {
    match v {
        Value::Integer(i) => Value::Float(*i as f64),
        other => other.clone(),
    }
}

/// The number at `path` (dotted, numbers index arrays), if there is one.
pub fn number_at(root: &Value, path: &str) -> Option<f64> {
    let mut at = root;
    for key in path.split('.') {
        at = match at {
            Value::Table(t) => t.get(key)?,
            Value::Array(a) => a.get(key.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    match at {
        Value::Float(x) => Some(*x),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// A value as a label (`300`, `0.3`, `rk4`).
pub fn label(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_ranges_and_refusals() {
        let p = Param::parse("plant.torque_limit=100,200,500").unwrap();
        assert_eq!(p.values, [Value::Integer(100), Value::Integer(200), Value::Integer(500)]);
        let p = Param::parse("simulation.integrator=rk4,dopri5").unwrap();
        assert_eq!(p.values[1], Value::String("dopri5".into()));
        let l = Param::parse("gains.k1=lin:0:1:11").unwrap();
        assert_eq!(l.values.len(), 11);
        assert_eq!(l.values[3], Value::Float(0.3));
        let g = Param::parse("x.y=log:1:1000:4").unwrap();
        assert_eq!(g.values, [Value::Float(1.0), Value::Float(10.0), Value::Float(100.0), Value::Float(1000.0)]);
        for bad in ["nopath", "=1", "a..b=1", "a=", "a=lin:1:2", "a=log:0:1:3", "a=lin:1:2:0", "a=1,,2"] {
            assert!(Param::parse(bad).is_err(), "{bad} was accepted");
        }
    }

    #[test]
    fn the_grid_is_the_product_first_parameter_outermost() {
        let a = Param::parse("a=1,2").unwrap();
        let b = Param::parse("b=x,y,z").unwrap();
        let g = grid(&[a, b]).unwrap();
        assert_eq!(g.len(), 6);
        assert_eq!(g[1], [Value::Integer(1), Value::String("y".into())]);
        assert_eq!(g[3], [Value::Integer(2), Value::String("x".into())]);
        let big = Param::parse("c=lin:0:1:1000").unwrap();
        assert!(grid(&[big.clone(), big]).is_err(), "a million points are refused");
    }

    #[test]
    fn a_number_on_an_array_sets_every_entry_and_absent_fields_are_made() {
        let mut v: Value = toml::from_str("[gains]\nk1 = [39.0, 48.0]\n[[chaos.fault]]\nrate = 0.1\n").unwrap();
        set(&mut v, "gains.k1", &Value::Integer(40), false).unwrap();
        assert_eq!(v["gains"]["k1"], Value::Array(vec![Value::Float(40.0), Value::Float(40.0)]));
        let fresh = v.clone();
        set(&mut v, "plant.torque_limit", &Value::Integer(300), false).unwrap();
        assert_eq!(v["plant"]["torque_limit"], Value::Integer(300));
        // The retry on the base (the field absent there): [v, v].
        let mut w = fresh;
        set(&mut w, "plant.torque_limit", &Value::Integer(300), true).unwrap();
        assert_eq!(w["plant"]["torque_limit"], Value::Array(vec![Value::Float(300.0), Value::Float(300.0)]));
        set(&mut v, "chaos.fault.0.rate", &Value::Float(0.5), false).unwrap();
        assert_eq!(v["chaos"]["fault"][0]["rate"], Value::Float(0.5));
        assert!(set(&mut v, "chaos.fault.3.rate", &Value::Float(0.5), false).is_err(), "past the end");
        assert!(set(&mut v, "gains.k1.x", &Value::Float(0.5), false).is_err(), "not an index");
        assert!(set(&mut v, "gains", &Value::Float(0.5), false).is_err(), "a table set to a number");
    }
}
