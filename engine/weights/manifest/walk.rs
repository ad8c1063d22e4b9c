//! The manifest's parts walked in the file's order (no names here: they are all in `mod.rs`).

use super::*;

/// A part that holds tensors, walked in the file's order.
pub(super) trait Tensors {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec));
}

impl Tensors for TensorSpec {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        put(self)
    }
}

impl Tensors for Affine {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        put(&self.weight);
        put(&self.bias);
    }
}

impl<T: Tensors> Tensors for [T] {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        for t in self {
            t.each(put);
        }
    }
}

impl<T: Tensors> Tensors for Option<T> {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        if let Some(t) = self {
            t.each(put);
        }
    }
}

impl Tensors for LayerSpec {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        for a in [
            &self.in_proj,
            &self.out_proj,
            &self.linear1,
            &self.linear2,
            &self.norm1,
            &self.norm2,
        ] {
            a.each(put);
        }
    }
}

impl Tensors for BlockSpec {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        self.c1.each(put);
        self.c2.each(put);
    }
}

impl Tensors for EncoderSpec {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        self.down.each(put);
        self.layers.each(put);
    }
}

impl Tensors for DecoderSpec {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        self.layers.each(put);
        self.up.each(put);
        self.proj.each(put);
    }
}

impl Tensors for SceneSpec {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        self.convs.each(put);
        self.fc.each(put);
    }
}

impl Tensors for DenoiserSpec {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        self.inp.each(put);
        self.t_emb.each(put);
        self.t_mlp0.each(put);
        self.t_mlp2.each(put);
        self.layers.each(put);
        self.film.each(put);
        self.out.each(put);
    }
}

impl Tensors for MotionSpec {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        self.encoder.each(put);
        self.noisy_encoder.each(put);
        self.decoder.each(put);
        if let Some(p) = &self.path {
            p.encoder.each(put);
            p.noisy_encoder.each(put);
            p.decoder.each(put);
        }
        self.scene_encoder.each(put);
        self.denoiser.each(put);
        self.alphas_cumprod.each(put);
        self.mean_pose.each(put);
    }
}

impl Tensors for PolicySpec {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        self.cm.each(put);
        self.cs.each(put);
        self.net.each(put);
        self.y_mean.each(put);
        self.y_std.each(put);
    }
}

impl Tensors for Manifest {
    fn each<'a>(&'a self, put: &mut dyn FnMut(&'a TensorSpec)) {
        self.motion.each(put);
        self.policy.each(put);
    }
}
