//! DDPM sampling of the movable object's 9-D pose (the paper's Algorithm 1).
//!
//! `x_T ~ N(0, I)`; for t = T..1: `x_{t-1} = (x_t - (1 - α_t) / sqrt(1 - ᾱ_t) · ε_θ(x_t, t)) / sqrt(α_t) + σ_t z`,
//! `z ~ N(0, I)` for t > 1 and 0 at t = 1, `σ_t² = β_t`. (The paper prints `sqrt(1 - α_t)` in
//! the denominator; DDPM's derivation, and any trained ε-model, need `sqrt(1 - ᾱ_t)`.)
//! Timesteps are 1-based as in the paper: step t uses `β_t = betas[t - 1]`.

use rand::Rng;

/// Dimension of the pose vector: translation + two rotation columns.
pub const POSE_DIM: usize = 9;
pub type PoseVec = [f32; POSE_DIM];

/// A DDPM noise schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    pub betas: Vec<f64>,
    pub alphas: Vec<f64>,
    pub alpha_bars: Vec<f64>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScheduleError {
    #[error("a schedule needs at least one step")]
    Empty,
    #[error("beta {index} is {value}: every beta must lie in (0, 1)")]
    BadBeta { index: usize, value: f64 },
}

impl Schedule {
    /// DDPM's linear schedule: β from `beta_start` to `beta_end` over `steps` (the paper: 200).
    pub fn linear(steps: usize, beta_start: f64, beta_end: f64) -> Result<Schedule, ScheduleError> {
        let betas = (0..steps)
            .map(|i| {
                if steps == 1 {
                    beta_start
                } else {
                    beta_start + (beta_end - beta_start) * i as f64 / (steps - 1) as f64
                }
            })
            .collect();
        Schedule::from_betas(betas)
    }

    /// A schedule from its betas (as a model's metadata stores them).
    pub fn from_betas(betas: Vec<f64>) -> Result<Schedule, ScheduleError> {
        if betas.is_empty() {
            return Err(ScheduleError::Empty);
        }
        if let Some((index, &value)) = betas
            .iter()
            .enumerate()
            .find(|(_, b)| !(**b > 0.0 && **b < 1.0))
        {
            return Err(ScheduleError::BadBeta { index, value });
        }
        let alphas: Vec<f64> = betas.iter().map(|b| 1.0 - b).collect();
        let alpha_bars = alphas
            .iter()
            .scan(1.0, |acc, a| {
                *acc *= a;
                Some(*acc)
            })
            .collect();
        Ok(Schedule {
            betas,
            alphas,
            alpha_bars,
        })
    }

    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// Log signal-to-noise ratio `λ_t = ln(sqrt(ᾱ_t) / sqrt(1 - ᾱ_t))` at timestep t (1-based):
    /// it falls as t grows.
    pub fn log_snr(&self, t: usize) -> f64 {
        let ab = self.alpha_bars[t - 1];
        0.5 * (ab / (1.0 - ab)).ln()
    }
}

/// Predicts the noise in a batch of noisy poses at timestep t (1-based).
pub trait NoisePredictor {
    type Error;
    fn predict(&mut self, x_t: &[PoseVec], t: usize) -> Result<Vec<PoseVec>, Self::Error>;
}

/// Sees the batch before the first step (`t` = T + 1: `x_T`) and after every denoising step
/// (`t` is the step just taken, so the batch is `x_{t-1}`; the last is 1, giving `x_0`).
pub trait DenoiseObserver {
    fn on_step(&mut self, _t: usize, _x: &[PoseVec]) {}
}

impl DenoiseObserver for () {}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SampleError<E> {
    #[error("noise predictor failed at step {t}: {source}")]
    Predictor { t: usize, source: E },
    #[error("noise predictor returned {got} poses for a batch of {expected} at step {t}")]
    BatchSize {
        t: usize,
        expected: usize,
        got: usize,
    },
    #[error("noise predictor returned a non-finite value at step {t}")]
    NonFinite { t: usize },
}

/// Where Algorithm 1's standard normals come from. `step` is 0 for `x_T` and t for the noise
/// added at step t (t >= 2); `sample` and `k` index the batch and the pose component.
pub trait NoiseSource {
    fn normal(&mut self, step: usize, sample: usize, k: usize) -> f32;
}

/// Draws from a seeded generator in loop order (x_T first, then step by step).
pub struct RngNoise<'a, R: Rng>(pub &'a mut R);

impl<R: Rng> NoiseSource for RngNoise<'_, R> {
    fn normal(&mut self, _step: usize, _sample: usize, _k: usize) -> f32 {
        crate::util::standard_normal(self.0)
    }
}

/// Algorithm 1 for a batch of `batch` poses. Deterministic in `rng`.
pub fn sample<P: NoisePredictor>(
    schedule: &Schedule,
    predictor: &mut P,
    batch: usize,
    rng: &mut impl Rng,
    observer: &mut dyn DenoiseObserver,
) -> Result<Vec<PoseVec>, SampleError<P::Error>> {
    sample_with_noise(schedule, predictor, batch, &mut RngNoise(rng), observer)
}

/// x_T: `batch` standard normal poses (step 0 of the noise source).
fn initial_noise(batch: usize, noise: &mut dyn NoiseSource) -> Vec<PoseVec> {
    (0..batch)
        .map(|i| std::array::from_fn(|k| noise.normal(0, i, k)))
        .collect()
}

/// One predictor call, checked: one finite prediction per pose in the batch.
fn checked_predict<P: NoisePredictor>(
    predictor: &mut P,
    x: &[PoseVec],
    t: usize,
) -> Result<Vec<PoseVec>, SampleError<P::Error>> {
    let eps = predictor
        .predict(x, t)
        .map_err(|source| SampleError::Predictor { t, source })?;
    if eps.len() != x.len() {
        return Err(SampleError::BatchSize {
            t,
            expected: x.len(),
            got: eps.len(),
        });
    }
    if eps.iter().flatten().any(|v| !v.is_finite()) {
        return Err(SampleError::NonFinite { t });
    }
    Ok(eps)
}

/// Algorithm 1 with the noise given (the PyTorch sampler, fed the same noise, must agree).
pub fn sample_with_noise<P: NoisePredictor>(
    schedule: &Schedule,
    predictor: &mut P,
    batch: usize,
    noise: &mut dyn NoiseSource,
    observer: &mut dyn DenoiseObserver,
) -> Result<Vec<PoseVec>, SampleError<P::Error>> {
    let mut x = initial_noise(batch, noise);
    observer.on_step(schedule.steps() + 1, &x);
    for t in (1..=schedule.steps()).rev() {
        let eps = checked_predict(predictor, &x, t)?;
        let (a, ab, b) = (
            schedule.alphas[t - 1],
            schedule.alpha_bars[t - 1],
            schedule.betas[t - 1],
        );
        let coef = (1.0 - a) / (1.0 - ab).sqrt();
        let sigma = if t > 1 { b.sqrt() } else { 0.0 };
        for (i, (xi, ei)) in x.iter_mut().zip(&eps).enumerate() {
            for k in 0..POSE_DIM {
                let z = if t > 1 {
                    noise.normal(t, i, k) as f64
                } else {
                    0.0
                };
                xi[k] = (((xi[k] as f64 - coef * ei[k] as f64) / a.sqrt()) + sigma * z) as f32;
            }
        }
        observer.on_step(t, &x);
    }
    Ok(x)
}

/// The timesteps a strided sampler visits, descending: `n` of the schedule's `total`, evenly
/// spaced and ending at 1 step from the data (`total` = 200, `n` = 20: 200, 190, ..., 10).
pub fn strided_timesteps(total: usize, n: usize) -> Vec<usize> {
    let n = n.clamp(1, total.max(1));
    let mut ts: Vec<usize> = (1..=n).rev().map(|i| (i * total).div_ceil(n)).collect();
    ts.dedup();
    ts
}

/// `n` timesteps from `total` down to 1, evenly spaced in log-SNR `λ = ln(sqrt(ᾱ / (1 - ᾱ)))`
/// (DPM-Solver's recommended grid): the last step starts one step from the data, so the final
/// jump to x0 does not shrink the spread as [`strided_timesteps`]' last jump (from total/n) does.
pub fn log_snr_timesteps(schedule: &Schedule, n: usize) -> Vec<usize> {
    let total = schedule.steps();
    let n = n.clamp(1, total.max(1));
    if n == 1 {
        return vec![total];
    }
    let (lo, hi) = (schedule.log_snr(total), schedule.log_snr(1));
    let mut ts: Vec<usize> = (0..n)
        .map(|i| {
            let target = lo + (hi - lo) * i as f64 / (n - 1) as f64;
            // λ falls with t: the timestep whose λ is nearest the target.
            (1..=total)
                .min_by(|&a, &b| {
                    (schedule.log_snr(a) - target)
                        .abs()
                        .total_cmp(&(schedule.log_snr(b) - target).abs())
                })
                .unwrap_or(1)
        })
        .collect();
    ts.dedup();
    ts
}

/// DDIM (Song et al. 2021) on the same trained noise predictor: visits `timesteps`
/// (descending, from [`strided_timesteps`]); from each `t` to the next `s` (0 after the last):
/// `x0 = (x_t - sqrt(1 - ᾱ_t) ε) / sqrt(ᾱ_t)`,
/// `x_s = sqrt(ᾱ_s) x0 + sqrt(1 - ᾱ_s - σ²) ε + σ z`, `σ = η sqrt((1 - ᾱ_s) / (1 - ᾱ_t)) sqrt(1 - ᾱ_t / ᾱ_s)`.
/// η = 0 is deterministic given `x_T`. The observer sees `x_T` (t = T + 1), then each `x_s`
/// reported as `s + 1` (so the last report is 1, giving `x_0`, as with DDPM).
pub fn sample_ddim<P: NoisePredictor>(
    schedule: &Schedule,
    predictor: &mut P,
    batch: usize,
    timesteps: &[usize],
    eta: f64,
    noise: &mut dyn NoiseSource,
    observer: &mut dyn DenoiseObserver,
) -> Result<Vec<PoseVec>, SampleError<P::Error>> {
    let mut x = initial_noise(batch, noise);
    observer.on_step(schedule.steps() + 1, &x);
    for (j, &t) in timesteps.iter().enumerate() {
        let s = timesteps.get(j + 1).copied().unwrap_or(0);
        let eps = checked_predict(predictor, &x, t)?;
        let ab_t = schedule.alpha_bars[t - 1];
        let ab_s = if s == 0 {
            1.0
        } else {
            schedule.alpha_bars[s - 1]
        };
        let sigma = eta
            * ((1.0 - ab_s) / (1.0 - ab_t) * (1.0 - ab_t / ab_s))
                .max(0.0)
                .sqrt();
        let dir = (1.0 - ab_s - sigma * sigma).max(0.0).sqrt();
        for (i, (xi, ei)) in x.iter_mut().zip(&eps).enumerate() {
            for k in 0..POSE_DIM {
                let e = ei[k] as f64;
                let x0 = (xi[k] as f64 - (1.0 - ab_t).sqrt() * e) / ab_t.sqrt();
                let z = if sigma > 0.0 {
                    noise.normal(t, i, k) as f64
                } else {
                    0.0
                };
                xi[k] = (ab_s.sqrt() * x0 + dir * e + sigma * z) as f32;
            }
        }
        observer.on_step(s + 1, &x);
    }
    Ok(x)
}

/// DPM-Solver++(2M) (Lu et al. 2022, the multistep second-order solver in data prediction) on
/// the same noise predictor and the same `timesteps` as [`sample_ddim`]. With
/// `α = sqrt(ᾱ)`, `σ = sqrt(1 - ᾱ)`, `λ = ln(α / σ)`, `h = λ_s - λ_t` and the predicted clean pose
/// `x0_t = (x_t - σ_t ε) / α_t`: `x_s = (σ_s / σ_t) x_t - α_s (e^{-h} - 1) D` with `D = x0_t` on the
/// first step (DDIM's step) and `D = (1 + 1/2r) x0_t - (1/2r) x0_prev`, `r = h_prev / h`, after
/// it; the last step (to s = 0, σ = 0) returns `x0` as DDIM does. Deterministic given `x_T`; the
/// observer sees the same steps as with DDIM. Second order reuses the previous prediction, so it
/// costs one network call per step, like DDIM, and is more accurate at few steps.
pub fn sample_dpm_solver<P: NoisePredictor>(
    schedule: &Schedule,
    predictor: &mut P,
    batch: usize,
    timesteps: &[usize],
    noise: &mut dyn NoiseSource,
    observer: &mut dyn DenoiseObserver,
) -> Result<Vec<PoseVec>, SampleError<P::Error>> {
    let alpha_sigma = |t: usize| {
        let ab = schedule.alpha_bars[t - 1];
        (ab.sqrt(), (1.0 - ab).sqrt())
    };
    let mut x = initial_noise(batch, noise);
    observer.on_step(schedule.steps() + 1, &x);
    // (the previous step's x0 predictions, its h).
    let mut previous: Option<(Vec<[f64; POSE_DIM]>, f64)> = None;
    for (j, &t) in timesteps.iter().enumerate() {
        let s = timesteps.get(j + 1).copied().unwrap_or(0);
        let eps = checked_predict(predictor, &x, t)?;
        let (a_t, sig_t) = alpha_sigma(t);
        let x0: Vec<[f64; POSE_DIM]> = x
            .iter()
            .zip(&eps)
            .map(|(xi, ei)| std::array::from_fn(|k| (xi[k] as f64 - sig_t * ei[k] as f64) / a_t))
            .collect();
        if s == 0 {
            for (xi, x0i) in x.iter_mut().zip(&x0) {
                *xi = std::array::from_fn(|k| x0i[k] as f32);
            }
            observer.on_step(1, &x);
            break;
        }
        let (a_s, sig_s) = alpha_sigma(s);
        let h = schedule.log_snr(s) - schedule.log_snr(t);
        let (c_x, c_d) = (sig_s / sig_t, -a_s * ((-h).exp() - 1.0));
        for (i, xi) in x.iter_mut().enumerate() {
            for k in 0..POSE_DIM {
                let d = match &previous {
                    Some((x0_prev, h_prev)) => {
                        let half_inv_r = 0.5 * h / h_prev;
                        (1.0 + half_inv_r) * x0[i][k] - half_inv_r * x0_prev[i][k]
                    }
                    None => x0[i][k],
                };
                xi[k] = (c_x * xi[k] as f64 + c_d * d) as f32;
            }
        }
        previous = Some((x0, h));
        observer.on_step(s + 1, &x);
    }
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The exact ε-predictor for data ~ N(mean, std² I): E[ε | x_t] in closed form.
    #[derive(Clone)]
    struct Gaussian {
        schedule: Schedule,
        mean: PoseVec,
        std: f64,
    }

    impl NoisePredictor for Gaussian {
        type Error = std::convert::Infallible;
        fn predict(
            &mut self,
            x_t: &[PoseVec],
            t: usize,
        ) -> Result<Vec<PoseVec>, std::convert::Infallible> {
            let ab = self.schedule.alpha_bars[t - 1];
            let var = ab * self.std * self.std + 1.0 - ab;
            Ok(x_t
                .iter()
                .map(|x| {
                    std::array::from_fn(|k| {
                        ((x[k] as f64 - ab.sqrt() * self.mean[k] as f64) * (1.0 - ab).sqrt() / var)
                            as f32
                    })
                })
                .collect())
        }
    }

    /// Records the timesteps the sampler reports.
    struct Steps(Vec<usize>);
    impl DenoiseObserver for Steps {
        fn on_step(&mut self, t: usize, _: &[PoseVec]) {
            self.0.push(t);
        }
    }

    fn gaussian() -> Gaussian {
        Gaussian {
            schedule: Schedule::linear(200, 1e-4, 0.02).unwrap(),
            mean: [0.3, -0.2, 0.05, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            std: 0.05,
        }
    }

    #[test]
    fn sampling_with_the_exact_predictor_recovers_the_data_distribution() {
        let mut model = gaussian();
        let schedule = model.schedule.clone();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 4000;
        let xs = sample(&schedule, &mut model, n, &mut rng, &mut ()).unwrap();
        for k in 0..POSE_DIM {
            let mean = xs.iter().map(|x| x[k] as f64).sum::<f64>() / n as f64;
            let var = xs.iter().map(|x| (x[k] as f64 - mean).powi(2)).sum::<f64>() / n as f64;
            assert!(
                (mean - model.mean[k] as f64).abs() < 0.01,
                "dim {k}: mean {mean}"
            );
            // 200 linear steps leave ᾱ_T ≈ 0.13, so a little prior remains: std within 20%.
            assert!(
                (var.sqrt() - model.std).abs() < 0.2 * model.std,
                "dim {k}: std {}",
                var.sqrt()
            );
        }
    }

    #[test]
    fn same_seed_same_trajectory_and_every_step_is_observed() {
        let schedule = Schedule::linear(200, 1e-4, 0.02).unwrap();
        let run = |seed| {
            let mut steps = Steps(vec![]);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let x = sample(&schedule, &mut gaussian(), 3, &mut rng, &mut steps).unwrap();
            (x, steps.0)
        };
        let (a, steps) = run(1);
        assert_eq!(a, run(1).0);
        assert_ne!(a, run(2).0);
        assert_eq!(
            steps,
            (1..=201).rev().collect::<Vec<_>>(),
            "x_T, then every step"
        );
    }

    #[test]
    fn strided_timesteps_are_even_and_end_next_to_the_data() {
        let ts = strided_timesteps(200, 20);
        assert_eq!(ts.len(), 20);
        assert_eq!((ts[0], ts[19]), (200, 10));
        assert_eq!(
            strided_timesteps(200, 200),
            (1..=200).rev().collect::<Vec<_>>()
        );
        assert_eq!(strided_timesteps(10, 3), vec![10, 7, 4]);
    }

    /// DDIM follows the probability-flow ODE, which for Gaussian data is affine:
    /// x_t = sqrt(ᾱ_t) μ + s_t u with s_t² = ᾱ_t σ² + 1 - ᾱ_t and u fixed along the path. Started
    /// from x_T ~ N(0, I) (not the true x_T marginal), the exact map gives mean
    /// μ - σ sqrt(ᾱ_T) μ / s_T and std σ / s_T. Checks `n` strided steps against that.
    fn check_ddim_against_the_exact_flow(std: f64, n_steps: usize) {
        let mut model = Gaussian { std, ..gaussian() };
        let schedule = model.schedule.clone();
        let ts = strided_timesteps(200, n_steps);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let xs = sample_ddim(
            &schedule,
            &mut model,
            4000,
            &ts,
            0.0,
            &mut RngNoise(&mut rng),
            &mut (),
        )
        .unwrap();
        let (mean_err, std_err) = flow_errors(&model, &xs);
        assert!(
            mean_err < 0.1 && std_err < 0.1,
            "{n_steps} steps, std {std}: mean error {mean_err}, std error {std_err} (of the exact std)"
        );
    }

    #[test]
    fn ddim_with_the_exact_predictor_follows_the_probability_flow() {
        // Every timestep: the narrow data of the DDPM test.
        check_ddim_against_the_exact_flow(0.05, 200);
        // 20 strided steps: exact enough where the data is not much narrower than the last
        // jump (t = 10 -> 0; for std 0.05 that jump shrinks the spread by ~20%: mode-seeking).
        check_ddim_against_the_exact_flow(0.5, 20);
    }

    /// Sample mean and std error (as fractions of the exact flow's std) of `xs` against the exact
    /// probability-flow map for data N(μ, std²), worst over the dimensions.
    fn flow_errors(model: &Gaussian, xs: &[PoseVec]) -> (f64, f64) {
        let schedule = &model.schedule;
        let ab_t = *schedule.alpha_bars.last().unwrap();
        let std = model.std;
        let s_t = (ab_t * std * std + 1.0 - ab_t).sqrt();
        let n = xs.len() as f64;
        let (mut mean_err, mut std_err) = (0.0f64, 0.0f64);
        for k in 0..POSE_DIM {
            let mu = model.mean[k] as f64;
            let (want_mean, want_std) = (mu - std * ab_t.sqrt() * mu / s_t, std / s_t);
            let mean = xs.iter().map(|x| x[k] as f64).sum::<f64>() / n;
            let var = xs.iter().map(|x| (x[k] as f64 - mean).powi(2)).sum::<f64>() / n;
            mean_err = mean_err.max((mean - want_mean).abs() / want_std);
            std_err = std_err.max((var.sqrt() - want_std).abs() / want_std);
        }
        (mean_err, std_err)
    }

    #[test]
    fn dpm_solver_follows_the_flow_closer_than_ddim_at_few_steps() {
        let model = Gaussian {
            std: 0.2,
            ..gaussian()
        };
        let schedule = model.schedule.clone();
        let draw = |dpm: bool, ts: &[usize]| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
            let mut m = model.clone();
            let noise = &mut RngNoise(&mut rng);
            if dpm {
                sample_dpm_solver(&schedule, &mut m, 4000, ts, noise, &mut ())
            } else {
                sample_ddim(&schedule, &mut m, 4000, ts, 0.0, noise, &mut ())
            }
            .unwrap()
        };
        // Two steps: the first is DDIM's, the last returns x0 in both: the same samples.
        let two = log_snr_timesteps(&schedule, 2);
        assert_eq!(two, vec![200, 1]);
        assert_eq!(draw(true, &two), draw(false, &two));
        for steps in [6, 10] {
            let grid = log_snr_timesteps(&schedule, steps);
            assert_eq!((grid.len(), grid[0], grid[steps - 1]), (steps, 200, 1));
            let (dpm_mean, dpm_std) = flow_errors(&model, &draw(true, &grid));
            // DDIM on its own strided grid (what `--solver ddim` runs) and on the same grid.
            let (ddim_mean, ddim_std) =
                flow_errors(&model, &draw(false, &strided_timesteps(200, steps)));
            let (_, ddim_same_grid_std) = flow_errors(&model, &draw(false, &grid));
            assert!(
                dpm_mean < 0.06 && dpm_std < 0.06,
                "{steps} steps: DPM-Solver++ mean error {dpm_mean}, std error {dpm_std} (of the exact std)"
            );
            assert!(
                dpm_std < ddim_std && dpm_std < ddim_same_grid_std && dpm_mean < ddim_mean,
                "{steps} steps: DPM-Solver++ ({dpm_mean}, {dpm_std}) should beat DDIM ({ddim_mean}, {ddim_std}; same grid std {ddim_same_grid_std})"
            );
        }
    }

    #[test]
    fn dpm_solver_is_deterministic_and_reports_the_strided_steps() {
        let schedule = Schedule::linear(200, 1e-4, 0.02).unwrap();
        let ts = log_snr_timesteps(&schedule, 10);
        let run = |seed| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut steps = Steps(vec![]);
            let x = sample_dpm_solver(
                &schedule,
                &mut gaussian(),
                16,
                &ts,
                &mut RngNoise(&mut rng),
                &mut steps,
            )
            .unwrap();
            (x, steps.0)
        };
        let (a, steps) = run(7);
        assert_eq!(a, run(7).0);
        assert_ne!(a, run(8).0);
        let mut want = vec![201];
        want.extend(ts.iter().skip(1).map(|s| s + 1));
        want.push(1);
        assert_eq!(steps, want, "x_T, then each strided step, then x_0");
    }

    #[test]
    fn ddim_at_eta_zero_is_deterministic_in_x_t() {
        let schedule = Schedule::linear(200, 1e-4, 0.02).unwrap();
        let ts = strided_timesteps(200, 20);
        let run = |seed| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            sample_ddim(
                &schedule,
                &mut gaussian(),
                16,
                &ts,
                0.0,
                &mut RngNoise(&mut rng),
                &mut (),
            )
            .unwrap()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    #[test]
    fn bad_schedules_and_bad_predictions_are_errors() {
        assert_eq!(Schedule::from_betas(vec![]), Err(ScheduleError::Empty));
        assert!(matches!(
            Schedule::from_betas(vec![0.1, 1.0]),
            Err(ScheduleError::BadBeta { index: 1, .. })
        ));
        struct Broken(bool);
        impl NoisePredictor for Broken {
            type Error = std::convert::Infallible;
            fn predict(
                &mut self,
                x: &[PoseVec],
                _: usize,
            ) -> Result<Vec<PoseVec>, std::convert::Infallible> {
                Ok(if self.0 {
                    vec![[f32::NAN; 9]; x.len()]
                } else {
                    vec![[0.0; 9]; x.len() + 1]
                })
            }
        }
        let s = Schedule::linear(10, 1e-4, 0.02).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        assert_eq!(
            sample(&s, &mut Broken(true), 2, &mut rng, &mut ()),
            Err(SampleError::NonFinite { t: 10 })
        );
        assert_eq!(
            sample(&s, &mut Broken(false), 2, &mut rng, &mut ()),
            Err(SampleError::BatchSize {
                t: 10,
                expected: 2,
                got: 3
            })
        );
    }
}
