//! The goal-pose diffusion model's Rust side. For now the DDPM sampler itself ([`ddpm`]): the
//! noise schedule and the paper's Algorithm 1 over any [`ddpm::NoisePredictor`]. The ONNX
//! predictor (text encoder, scene encoder, denoiser step) is issue 5 and plugs in here.

pub mod ddpm;
