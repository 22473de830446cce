//! Array shapes: the rows of 7 a `MultiArray` layout describes (ROS 2 CDR or JSON), and a
//! pose given as 3 or 7 numbers.

use crate::error::DecodeError;
use crate::event::Action;

/// Rows of 7 from a `MultiArray` layout (SPEC: ω × 7 from `layout.dim` when present, else
/// length / 7; `layout.data_offset` honoured; the row step is the last dimension's stride
/// when it is at least 7).
pub(super) fn rows_from_layout(
    sizes: &[f64],
    strides: &[f64],
    data_offset: f64,
    data: &[f64],
) -> Result<Vec<Action>, DecodeError> {
    let as_index = |v: f64, what: &str| -> Result<usize, DecodeError> {
        if v >= 0.0 && v.fract() == 0.0 && v <= data.len() as f64 * 8.0 + 8.0 {
            Ok(v as usize)
        } else {
            Err(DecodeError::new(format!(
                "layout {what} {v} is not a valid count"
            )))
        }
    };
    let offset = as_index(data_offset, "data_offset")?;
    let avail = data.len().checked_sub(offset).ok_or_else(|| {
        DecodeError::new(format!(
            "layout data_offset {offset} is past the {} values of data",
            data.len()
        ))
    })?;
    let first = sizes.iter().position(|&s| s != 1.0).unwrap_or(sizes.len());
    let (rows, step) = match &sizes[first..] {
        [] if sizes.is_empty() => whole_rows(avail)?,
        [] => {
            return Err(DecodeError::new(
                "layout holds a single value; actions are omega x 7",
            ));
        }
        [n] => {
            let n = as_index(*n, "size")?;
            if n % 7 != 0 {
                return Err(DecodeError::new(format!(
                    "layout has one dimension of {n}, not a multiple of 7"
                )));
            }
            (n / 7, 7)
        }
        [r, c] => {
            let (r, c) = (as_index(*r, "size")?, as_index(*c, "size")?);
            if c != 7 {
                return Err(DecodeError::new(format!(
                    "layout is {r} x {c}; actions are omega x 7"
                )));
            }
            let stride = match strides.last() {
                Some(&s) => as_index(s, "stride")?,
                None => 7,
            };
            (r, stride.max(7))
        }
        _ => {
            return Err(DecodeError::new(format!(
                "layout has {} dimensions; actions are omega x 7",
                sizes.len()
            )));
        }
    };
    if rows == 0 {
        return Err(DecodeError::new("the chunk holds no actions"));
    }
    let need = (rows - 1)
        .checked_mul(step)
        .and_then(|v| v.checked_add(7))
        .unwrap_or(usize::MAX);
    if need > avail {
        return Err(DecodeError::new(format!(
            "layout needs {need} values after data_offset {offset}; data has {avail}"
        )));
    }
    let rest = &data[offset..];
    Ok((0..rows)
        .map(|i| {
            let mut a = [0.0; 7];
            if let Some(row) = rest.get(i * step..i * step + 7) {
                a.copy_from_slice(row);
            }
            a
        })
        .collect())
}

fn whole_rows(n: usize) -> Result<(usize, usize), DecodeError> {
    if n % 7 != 0 {
        return Err(DecodeError::new(format!(
            "{n} values is not a whole number of 7-value actions"
        )));
    }
    Ok((n / 7, 7))
}

pub(super) fn pose_from_numbers(v: &[f64]) -> Result<([f64; 3], Option<[f64; 4]>), DecodeError> {
    match v {
        [x, y, z] => Ok(([*x, *y, *z], None)),
        [x, y, z, qx, qy, qz, qw, ..] => Ok(([*x, *y, *z], Some([*qx, *qy, *qz, *qw]))),
        _ => Err(DecodeError::new(format!(
            "a pose array holds 3 or 7 numbers, not {}",
            v.len()
        ))),
    }
}
