//! A diffusion-model checkpoint carries the data normaliser, and Python's `safetensors` reads it.

use std::collections::BTreeMap;

use burn::tensor::{Tensor, TensorData};
use ssd_data::{Normalizer, NormalizerKind};
use ssd_model::{BackendKind, ConditionPromptedUnet, TrajectoryShape, UnetPreset, reinitialize};

fn checkpoint(dir: &std::path::Path) -> (std::path::PathBuf, Normalizer, ConditionPromptedUnet) {
    let device = BackendKind::Flex.device().unwrap();
    let shape = TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 8 };
    let model = reinitialize(UnetPreset::Tiny.config().init(&shape, &device).unwrap(), 1);
    // A min-max normaliser of [obs | act] rows, as the trainer fits it.
    let rows: Vec<f32> = (0..600).map(|i| (i % 13) as f32 - (i % 6) as f32 * 0.5).collect();
    let normalizer = Normalizer::fit(NormalizerKind::MinMax, &rows, 6);
    let path = dir.join("model.safetensors");
    let extra = BTreeMap::from([("ssd.normalizer".to_string(), normalizer.to_json())]);
    model.save(&path, &extra).unwrap();
    (path, normalizer, model)
}

#[test]
fn a_checkpoint_brings_back_its_normaliser_and_network() {
    let dir = tempfile::tempdir().unwrap();
    let (path, normalizer, model) = checkpoint(dir.path());
    let device = BackendKind::Flex.device().unwrap();
    let (loaded, metadata) = ConditionPromptedUnet::load(&path, &device).unwrap();
    let back = Normalizer::from_json(&metadata["ssd.normalizer"]).unwrap();
    let mut a = vec![0.3f32, -2.0, 5.0, 1.0, 0.0, 4.0];
    let mut b = a.clone();
    normalizer.normalize(&mut a);
    back.normalize(&mut b);
    assert_eq!(a, b);

    let x = Tensor::<3>::from_data(TensorData::new(vec![0.1f32; 9 * 6], [1, 9, 6]), &device);
    let t = Tensor::<1>::from_floats([4.0], &device);
    let (g, v) = (Tensor::<2>::zeros([1, 2], &device), Tensor::<2>::ones([1, 1], &device));
    let out = |m: &ConditionPromptedUnet| {
        m.forward(x.clone(), t.clone(), g.clone(), v.clone())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    assert_eq!(out(&model), out(&loaded));
}

#[test]
fn python_safetensors_reads_our_checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _, _) = checkpoint(dir.path());
    let script = r#"
import json, sys
from safetensors import safe_open
with safe_open(sys.argv[1], framework="numpy") as f:
    meta = f.metadata()
    shapes = {k: list(f.get_tensor(k).shape) for k in f.keys()}
    dtypes = sorted({str(f.get_tensor(k).dtype) for k in f.keys()})
print(json.dumps({"metadata": meta, "shapes": shapes, "dtypes": dtypes}))
"#;
    let Some(out) = ssd_tests::run_test_python(script, &path) else { return };
    assert!(out.status.success(), "safetensors failed: {}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let meta = &report["metadata"];
    assert_eq!(meta["ssd.format"], "ssd-model/1");
    assert!(meta["ssd.unet"].as_str().unwrap().contains("\"dim\":16"), "{meta}");
    assert!(meta["ssd.normalizer"].as_str().unwrap().contains("min"), "{meta}");
    // Linear weights are [d_in, d_out]: the token embedding maps obs + act = 6 to dim 16.
    assert_eq!(report["shapes"]["token_embed.weight"], serde_json::json!([6, 16]));
    assert_eq!(report["shapes"]["position"], serde_json::json!([10, 16]));
    assert_eq!(report["dtypes"], serde_json::json!(["float32"]));
}
