//! GoFAR's running normaliser (`mpi_utils/normalizer.py`): every sampled batch is added to
//! running sums before it is normalised, `std = sqrt(max(eps^2, E[x^2] - E[x]^2))` with
//! `eps = 0.01`, the count starting at 1, and normalised values clipped to `[-5, 5]`.

/// Per-dimension running sums and the mean and standard deviation they give.
/// Serialised as its sums, bit for bit (a resumed run normalises as the uninterrupted one).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(into = "Sums", from = "Sums")]
pub struct RunningNormalizer {
    sum: Vec<f64>,
    sumsq: Vec<f64>,
    count: f64,
    mean: Vec<f32>,
    std: Vec<f32>,
}

/// A normaliser's sums as the bits of their `f64`s (JSON's decimal floats need not read back
/// to the same bits).
#[derive(serde::Serialize, serde::Deserialize)]
struct Sums {
    sum: Vec<u64>,
    sumsq: Vec<u64>,
    count: u64,
}

impl From<RunningNormalizer> for Sums {
    fn from(n: RunningNormalizer) -> Self {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect();
        Sums { sum: bits(&n.sum), sumsq: bits(&n.sumsq), count: n.count.to_bits() }
    }
}

impl From<Sums> for RunningNormalizer {
    fn from(s: Sums) -> Self {
        let floats = |v: &[u64]| v.iter().map(|&b| f64::from_bits(b)).collect::<Vec<_>>();
        let dim = s.sum.len();
        let mut n = RunningNormalizer {
            sum: floats(&s.sum),
            sumsq: floats(&s.sumsq),
            count: f64::from_bits(s.count),
            mean: vec![0.0; dim],
            std: vec![EPS as f32; dim],
        };
        n.refresh();
        n
    }
}

/// GoFAR's `eps` (the least standard deviation) and clip range.
const EPS: f64 = 0.01;
const CLIP: f32 = 5.0;

impl RunningNormalizer {
    /// A normaliser of `dim`-wide rows with nothing added yet (mean 0, std `eps`).
    pub fn new(dim: usize) -> Self {
        RunningNormalizer {
            sum: vec![0.0; dim],
            sumsq: vec![0.0; dim],
            count: 1.0,
            mean: vec![0.0; dim],
            std: vec![EPS as f32; dim],
        }
    }

    /// Adds the rows of `rows` (row-major) to the sums and recomputes mean and std.
    pub fn update(&mut self, rows: &[f32]) {
        let dim = self.sum.len();
        for row in rows.chunks_exact(dim) {
            for (j, &x) in row.iter().enumerate() {
                self.sum[j] += x as f64;
                self.sumsq[j] += (x as f64) * (x as f64);
            }
            self.count += 1.0;
        }
        self.refresh();
    }

    /// Mean and std from the sums.
    fn refresh(&mut self) {
        for j in 0..self.sum.len() {
            let mean = self.sum[j] / self.count;
            let var = self.sumsq[j] / self.count - mean * mean;
            self.mean[j] = mean as f32;
            self.std[j] = var.max(EPS * EPS).sqrt() as f32;
        }
    }

    /// `clip((x - mean) / std, -5, 5)` of each row of `rows`, in place.
    pub fn normalize(&self, rows: &mut [f32]) {
        let dim = self.sum.len();
        for row in rows.chunks_exact_mut(dim) {
            for (j, x) in row.iter_mut().enumerate() {
                *x = ((*x - self.mean[j]) / self.std[j]).clamp(-CLIP, CLIP);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_running_statistics_are_those_of_the_rows_added() {
        let mut n = RunningNormalizer::new(2);
        n.update(&[1.0, 10.0, 3.0, 10.0]);
        // Count 3 (it starts at 1): mean = sum / 3.
        let mut x = [4.0 / 3.0, 20.0 / 3.0];
        n.normalize(&mut x);
        assert!(x.iter().all(|v| v.abs() < 1e-5), "{x:?}");
        let mut far = [1000.0, 20.0 / 3.0];
        n.normalize(&mut far);
        assert_eq!(far[0], 5.0, "clipped");
    }
}
