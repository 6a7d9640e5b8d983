use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Where tensors live.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    /// CUDA if libtorch sees a GPU, else the CPU. The default.
    #[default]
    Auto,
    /// The CPU.
    Cpu,
    /// The first CUDA device; an error when there is none.
    Cuda,
}

/// A device that cannot be had.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[non_exhaustive]
pub enum DeviceError {
    /// `cuda` was asked for, and libtorch sees no GPU (or is the CPU build).
    #[error(
        "--device cuda: libtorch sees no CUDA device (the CPU libtorch of scripts/setup.sh has none; set LIBTORCH_USE_PYTORCH=1 with a CUDA torch)"
    )]
    NoCuda,
    /// Not `auto`, `cpu` or `cuda`.
    #[error("unknown device {0:?} (auto, cpu, cuda)")]
    Unknown(String),
}

impl DeviceChoice {
    /// The tch device this choice resolves to on this machine.
    pub fn resolve(self) -> Result<tch::Device, DeviceError> {
        match self {
            DeviceChoice::Cpu => Ok(tch::Device::Cpu),
            DeviceChoice::Auto => Ok(tch::Device::cuda_if_available()),
            DeviceChoice::Cuda if tch::Cuda::is_available() => Ok(tch::Device::Cuda(0)),
            DeviceChoice::Cuda => Err(DeviceError::NoCuda),
        }
    }
}

impl FromStr for DeviceChoice {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "cuda" => Ok(Self::Cuda),
            other => Err(DeviceError::Unknown(other.into())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Kind, Tensor, nn, nn::Module, nn::OptimizerConfig};

    /// tch smoke test: libtorch loads, computes, differentiates, optimises, and round-trips
    /// weights through safetensors.
    #[test]
    fn libtorch_computes_learns_and_saves() {
        let _rng = crate::torch_rng_lock();
        let device = DeviceChoice::Cpu.resolve().unwrap();
        let a = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0])
            .reshape([2, 2])
            .to_device(device);
        let b = a.matmul(&a);
        assert_eq!(
            Vec::<f32>::try_from(b.flatten(0, -1)).unwrap(),
            vec![7.0, 10.0, 15.0, 22.0]
        );

        tch::manual_seed(0);
        let vs = nn::VarStore::new(device);
        let lin = nn::linear(vs.root() / "lin", 3, 1, Default::default());
        let mut opt = nn::Adam::default().build(&vs, 0.05).unwrap();
        let x = Tensor::randn([64, 3], (Kind::Float, device));
        let w = Tensor::from_slice(&[0.5f32, -1.0, 2.0]).reshape([3, 1]);
        let y = x.matmul(&w) + 0.3;
        let mut loss = f64::INFINITY;
        for _ in 0..400 {
            let l = lin.forward(&x).mse_loss(&y, tch::Reduction::Mean);
            opt.backward_step(&l);
            loss = l.double_value(&[]);
        }
        assert!(loss < 1e-3, "loss {loss}");

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        vs.save(&path).unwrap();
        let mut vs2 = nn::VarStore::new(device);
        let lin2 = nn::linear(vs2.root() / "lin", 3, 1, Default::default());
        vs2.load(&path).unwrap();
        let diff = (lin.forward(&x) - lin2.forward(&x))
            .abs()
            .max()
            .double_value(&[]);
        assert_eq!(diff, 0.0);
    }

    #[test]
    fn parses_choices() {
        let _rng = crate::torch_rng_lock();
        assert_eq!("cpu".parse::<DeviceChoice>().unwrap(), DeviceChoice::Cpu);
        assert!("tpu".parse::<DeviceChoice>().is_err());
        if !tch::Cuda::is_available() {
            assert_eq!(DeviceChoice::Auto.resolve().unwrap(), tch::Device::Cpu);
            assert_eq!(DeviceChoice::Cuda.resolve(), Err(DeviceError::NoCuda));
        }
    }
}
