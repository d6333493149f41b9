//! The seed's traversability network (4.6.3) on the CPU: two 2 x 2 convolutions of `filters`
//! each followed by 2 x 2 max pooling, the robot's roll and pitch concatenated after
//! flattening, dense `dense`-`dense`-1, leaky ReLU (slope 0.02) everywhere but the sigmoid
//! output; Adam on the binary cross-entropy.
//!
//! Written out by hand rather than on a tensor library: the layers are tiny (2 x 2 kernels,
//! one input channel) and a tensor library spends its time in generic elementwise kernels
//! here (candle 0.11 on this machine: 54 training samples/s for the seed's network, its
//! leaky ReLU alone 62 ms a batch of 64); these loops run contiguous rows the compiler
//! vectorises, and every sum is taken in a fixed order, so training is bit-for-bit
//! repeatable on any number of threads. `tests.rs` checks every gradient against finite
//! differences.

use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The network's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Arch {
    /// Input image size (pixels), after any downsampling: `[width, height]`.
    pub input: [usize; 2],
    /// Each input pixel averages `downsample x downsample` camera pixels (1: the seed's
    /// full 64 x 48 image).
    pub downsample: usize,
    /// Filters of each convolution (seed: 32).
    pub filters: usize,
    /// Width of the two hidden dense layers (seed: 256).
    pub dense: usize,
}

impl Arch {
    /// The seed's network on a 64 x 48 image.
    pub const SEED: Arch = Arch {
        input: [64, 48],
        downsample: 1,
        filters: 32,
        dense: 256,
    };
    /// The seed's layers on the image averaged 2 x 2 (32 x 24): a quarter of the
    /// convolution work and a quarter of the weights.
    pub const HALF: Arch = Arch {
        input: [32, 24],
        downsample: 2,
        filters: 32,
        dense: 256,
    };

    /// A small network on the image averaged 4 x 4 (16 x 12), 16 filters, dense 64: for
    /// a few hundred samples, where the seed's 1.4 million weights only memorise.
    pub const SMALL: Arch = Arch {
        input: [16, 12],
        downsample: 4,
        filters: 16,
        dense: 64,
    };

    fn dims(&self) -> Dims {
        let [w0, h0] = self.input;
        let (w1, h1) = (w0 - 1, h0 - 1); // conv1 output
        let (pw1, ph1) = (w1 / 2, h1 / 2); // pool1
        let (w2, h2) = (pw1 - 1, ph1 - 1); // conv2
        let (pw2, ph2) = (w2 / 2, h2 / 2); // pool2
        let f = self.filters;
        let flat = f * pw2 * ph2 + 2;
        let d = self.dense;
        let mut o = 0;
        let mut take = |n: usize| {
            let at = o;
            o += n;
            at
        };
        let layout = Layout {
            w1: take(f * 4),
            b1: take(f),
            w2: take(f * f * 4),
            b2: take(f),
            w3: take(d * flat),
            b3: take(d),
            w4: take(d * d),
            b4: take(d),
            w5: take(d),
            b5: take(1),
        };
        Dims {
            w0,
            w1,
            h1,
            pw1,
            ph1,
            w2,
            h2,
            f,
            flat,
            d,
            layout,
            params: o,
        }
    }

    /// Number of weights and biases.
    pub fn params(&self) -> usize {
        self.dims().params
    }

    /// Whether the layers fit the input (each stage at least one pixel).
    pub fn valid(&self) -> bool {
        let [w, h] = self.input;
        self.filters > 0 && self.dense > 0 && self.downsample > 0 && w >= 6 && h >= 6
    }
}

#[derive(Debug, Clone, Copy)]
struct Layout {
    w1: usize,
    b1: usize,
    w2: usize,
    b2: usize,
    w3: usize,
    b3: usize,
    w4: usize,
    b4: usize,
    w5: usize,
    b5: usize,
}

#[derive(Debug, Clone, Copy)]
struct Dims {
    w0: usize,
    w1: usize,
    h1: usize,
    pw1: usize,
    ph1: usize,
    w2: usize,
    h2: usize,
    f: usize,
    flat: usize,
    d: usize,
    layout: Layout,
    params: usize,
}

/// Leaky ReLU slope (seed Eq. 4.3).
pub const LEAK: f32 = 0.02;

fn leaky(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        LEAK * x
    }
}

fn leaky_grad(z: f32) -> f32 {
    if z > 0.0 {
        1.0
    } else {
        LEAK
    }
}

/// The network: its shape and every weight, one flat vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Net {
    pub arch: Arch,
    pub weights: Vec<f32>,
}

/// One input: the image (`arch.input`, row-major from the top-left, each pixel in 0..1)
/// and roll and pitch (each in 0..1).
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    pub image: &'a [f32],
    pub attitude: [f32; 2],
}

/// What a forward pass keeps for the backward pass.
struct Trace {
    z1: Vec<f32>,
    p1: Vec<f32>,
    a1: Vec<u32>,
    patch: Vec<f32>,
    z2: Vec<f32>,
    x3: Vec<f32>,
    a2: Vec<u32>,
    z3: Vec<f32>,
    h3: Vec<f32>,
    z4: Vec<f32>,
    h4: Vec<f32>,
    logit: f32,
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Eight partial sums: vectorises, and the order is fixed.
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// 2 x 2 max pooling of `c` channels of `w x h` into `w/2 x h/2`; the index of each
/// maximum in `arg`.
fn pool(z: &[f32], c: usize, w: usize, h: usize, out: &mut [f32], arg: &mut [u32]) {
    let (pw, ph) = (w / 2, h / 2);
    for ch in 0..c {
        let base = ch * w * h;
        for py in 0..ph {
            for px in 0..pw {
                let mut best = f32::NEG_INFINITY;
                let mut at = 0;
                for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let i = base + (2 * py + dy) * w + 2 * px + dx;
                    if z[i] > best {
                        best = z[i];
                        at = i;
                    }
                }
                let o = ch * pw * ph + py * pw + px;
                out[o] = leaky(best);
                arg[o] = at as u32;
            }
        }
    }
}

impl Net {
    /// A network with Glorot-uniform weights and zero biases (Keras' defaults) drawn from
    /// `seed`.
    pub fn new(arch: Arch, seed: u64) -> Net {
        let d = arch.dims();
        let l = d.layout;
        let mut w = vec![0f32; d.params];
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut glorot = |w: &mut [f32], fan_in: usize, fan_out: usize| {
            let lim = (6.0 / (fan_in + fan_out) as f64).sqrt() as f32;
            for x in w {
                *x = rng.random_range(-lim..lim);
            }
        };
        let f = d.f;
        glorot(&mut w[l.w1..l.b1], 4, 4 * f);
        glorot(&mut w[l.w2..l.b2], 4 * f, 4 * f);
        glorot(&mut w[l.w3..l.b3], d.flat, d.d);
        glorot(&mut w[l.w4..l.b4], d.d, d.d);
        glorot(&mut w[l.w5..l.b5], d.d, 1);
        Net { arch, weights: w }
    }

    fn forward(&self, x: &Input) -> Trace {
        let d = self.arch.dims();
        let l = d.layout;
        let w = &self.weights;
        let f = d.f;
        // conv1: one channel in.
        let mut z1 = vec![0f32; f * d.w1 * d.h1];
        for ch in 0..f {
            let k = &w[l.w1 + ch * 4..l.w1 + ch * 4 + 4];
            let b = w[l.b1 + ch];
            for y in 0..d.h1 {
                let out = &mut z1[(ch * d.h1 + y) * d.w1..(ch * d.h1 + y + 1) * d.w1];
                out.fill(b);
                for (ky, kx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let row = &x.image[(y + ky) * d.w0 + kx..(y + ky) * d.w0 + kx + d.w1];
                    axpy(out, k[ky * 2 + kx], row);
                }
            }
        }
        let mut p1 = vec![0f32; f * d.pw1 * d.ph1];
        let mut a1 = vec![0u32; p1.len()];
        pool(&z1, f, d.w1, d.h1, &mut p1, &mut a1);
        // conv2: f channels in, as one dot product of 4f per output (im2col).
        let (np, kc) = (d.h2 * d.w2, 4 * f);
        let mut patch = vec![0f32; np * kc];
        for y in 0..d.h2 {
            for x in 0..d.w2 {
                let row = &mut patch[(y * d.w2 + x) * kc..(y * d.w2 + x + 1) * kc];
                for c in 0..f {
                    for (k, (ky, kx)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
                        row[c * 4 + k] = p1[(c * d.ph1 + y + ky) * d.pw1 + x + kx];
                    }
                }
            }
        }
        let mut z2 = vec![0f32; f * np];
        for o in 0..f {
            let k = &w[l.w2 + o * kc..l.w2 + (o + 1) * kc];
            let b = w[l.b2 + o];
            for (pos, z) in z2[o * np..(o + 1) * np].iter_mut().enumerate() {
                *z = b + dot(k, &patch[pos * kc..(pos + 1) * kc]);
            }
        }
        let mut x3 = vec![0f32; d.flat];
        let mut a2 = vec![0u32; d.flat - 2];
        pool(&z2, f, d.w2, d.h2, &mut x3[..d.flat - 2], &mut a2);
        x3[d.flat - 2] = x.attitude[0];
        x3[d.flat - 1] = x.attitude[1];
        let dense = |wo: usize, bo: usize, n_in: usize, input: &[f32], n_out: usize| {
            (0..n_out)
                .map(|o| w[bo + o] + dot(&w[wo + o * n_in..wo + (o + 1) * n_in], input))
                .collect::<Vec<f32>>()
        };
        let z3 = dense(l.w3, l.b3, d.flat, &x3, d.d);
        let h3: Vec<f32> = z3.iter().map(|&z| leaky(z)).collect();
        let z4 = dense(l.w4, l.b4, d.d, &h3, d.d);
        let h4: Vec<f32> = z4.iter().map(|&z| leaky(z)).collect();
        let logit = w[l.b5] + dot(&w[l.w5..l.w5 + d.d], &h4);
        Trace {
            z1,
            p1,
            a1,
            patch,
            z2,
            x3,
            a2,
            z3,
            h3,
            z4,
            h4,
            logit,
        }
    }

    /// The logit of "traversable" for one input.
    pub fn logit(&self, x: &Input) -> f32 {
        self.forward(x).logit
    }

    /// The probability that the input is traversable.
    pub fn predict(&self, x: &Input) -> f32 {
        sigmoid(self.logit(x))
    }

    /// Adds `scale * dLoss/dw` of one sample's binary cross-entropy (label `y`) to
    /// `grad`, except dense 1's weight gradient: its input and output gradient go to
    /// `dense1` for [`Net::gradient`] to add a chunk at a time (the layer's weights are most
    /// of the network: one pass over them per chunk, not per sample). Returns the loss and
    /// the logit.
    fn backward(
        &self,
        x: &Input,
        y: f32,
        scale: f32,
        grad: &mut [f32],
        dense1: &mut Vec<(Vec<f32>, Vec<f32>)>,
    ) -> (f32, f32) {
        let d = self.arch.dims();
        let l = d.layout;
        let w = &self.weights;
        let f = d.f;
        let t = self.forward(x);
        let p = sigmoid(t.logit);
        let loss = bce(t.logit, y);
        let g = (p - y) * scale;
        // Output layer.
        grad[l.b5] += g;
        axpy(&mut grad[l.w5..l.w5 + d.d], g, &t.h4);
        let dz4: Vec<f32> = (0..d.d)
            .map(|o| g * w[l.w5 + o] * leaky_grad(t.z4[o]))
            .collect();
        // Dense 2.
        let mut dh3 = vec![0f32; d.d];
        for o in 0..d.d {
            let gz = dz4[o];
            grad[l.b4 + o] += gz;
            axpy(&mut grad[l.w4 + o * d.d..l.w4 + (o + 1) * d.d], gz, &t.h3);
            axpy(&mut dh3, gz, &w[l.w4 + o * d.d..l.w4 + (o + 1) * d.d]);
        }
        // Dense 1.
        let mut dx3 = vec![0f32; d.flat];
        let mut dz3 = vec![0f32; d.d];
        for o in 0..d.d {
            let gz = dh3[o] * leaky_grad(t.z3[o]);
            dz3[o] = gz;
            grad[l.b3 + o] += gz;
            axpy(&mut dx3, gz, &w[l.w3 + o * d.flat..l.w3 + (o + 1) * d.flat]);
        }
        // Pool 2 and conv2's activation.
        let mut dz2 = vec![0f32; t.z2.len()];
        for (i, &at) in t.a2.iter().enumerate() {
            let at = at as usize;
            dz2[at] += dx3[i] * leaky_grad(t.z2[at]);
        }
        // Conv2 (im2col): only pooled maxima carry gradient, a quarter of the outputs.
        let (np, kc) = (d.h2 * d.w2, 4 * f);
        let mut dpatch = vec![0f32; np * kc];
        for o in 0..f {
            let gz = &dz2[o * np..(o + 1) * np];
            grad[l.b2 + o] += gz.iter().sum::<f32>();
            let kw = l.w2 + o * kc;
            for (pos, &g) in gz.iter().enumerate() {
                if g != 0.0 {
                    axpy(
                        &mut grad[kw..kw + kc],
                        g,
                        &t.patch[pos * kc..(pos + 1) * kc],
                    );
                    axpy(&mut dpatch[pos * kc..(pos + 1) * kc], g, &w[kw..kw + kc]);
                }
            }
        }
        let mut dp1 = vec![0f32; t.p1.len()];
        for y in 0..d.h2 {
            for x in 0..d.w2 {
                let row = &dpatch[(y * d.w2 + x) * kc..(y * d.w2 + x + 1) * kc];
                for c in 0..f {
                    for (k, (ky, kx)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
                        dp1[(c * d.ph1 + y + ky) * d.pw1 + x + kx] += row[c * 4 + k];
                    }
                }
            }
        }
        // Pool 1 and conv1's activation.
        let mut dz1 = vec![0f32; t.z1.len()];
        for (i, &at) in t.a1.iter().enumerate() {
            let at = at as usize;
            dz1[at] += dp1[i] * leaky_grad(t.z1[at]);
        }
        // Conv1.
        for ch in 0..f {
            for y in 0..d.h1 {
                let gz = &dz1[(ch * d.h1 + y) * d.w1..(ch * d.h1 + y + 1) * d.w1];
                grad[l.b1 + ch] += gz.iter().sum::<f32>();
                for (ky, kx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let row = &x.image[(y + ky) * d.w0 + kx..(y + ky) * d.w0 + kx + d.w1];
                    grad[l.w1 + ch * 4 + ky * 2 + kx] += dot(gz, row);
                }
            }
        }
        dense1.push((t.x3, dz3));
        (loss, t.logit)
    }

    /// Mean loss, samples called right (the weights' own verdicts before the step) and the
    /// gradient over `batch` (inputs with labels), computed in chunks of [`CHUNK`] samples
    /// on all cores and summed in a fixed order.
    pub fn gradient(&self, batch: &[(Input, f32)]) -> (f32, usize, Vec<f32>) {
        let n = self.weights.len();
        let scale = 1.0 / batch.len().max(1) as f32;
        let parts: Vec<(f32, usize, Vec<f32>)> = batch
            .par_chunks(CHUNK)
            .map(|chunk| {
                let mut g = vec![0f32; n];
                let mut dense1 = Vec::with_capacity(chunk.len());
                let (mut loss, mut right) = (0.0, 0);
                for (x, y) in chunk {
                    let (l, z) = self.backward(x, *y, scale, &mut g, &mut dense1);
                    loss += l;
                    right += ((z >= 0.0) == (*y > 0.5)) as usize;
                }
                let d = self.arch.dims();
                let w3 = d.layout.w3;
                for o in 0..d.d {
                    let row = &mut g[w3 + o * d.flat..w3 + (o + 1) * d.flat];
                    for (x3, dz3) in &dense1 {
                        axpy(row, dz3[o], x3);
                    }
                }
                (loss, right, g)
            })
            .collect();
        let mut grad = vec![0f32; n];
        let (mut loss, mut right) = (0.0, 0);
        for (l, r, g) in parts {
            loss += l;
            right += r;
            axpy(&mut grad, 1.0, &g);
        }
        (loss * scale, right, grad)
    }
}

/// Samples a gradient chunk holds (fixed, so sums do not depend on the thread count).
pub const CHUNK: usize = 8;

pub fn sigmoid(z: f32) -> f32 {
    1.0 / (1.0 + (-z).exp())
}

/// Binary cross-entropy of a logit against label `y`, computed stably.
pub fn bce(z: f32, y: f32) -> f32 {
    z.max(0.0) - z * y + (-z.abs()).exp().ln_1p()
}

/// Adam (Kingma and Ba; Keras' defaults: beta 0.9 / 0.999, epsilon 1e-7).
#[derive(Debug, Clone)]
pub struct Adam {
    pub lr: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

impl Adam {
    pub fn new(params: usize, lr: f32) -> Adam {
        Adam {
            lr,
            m: vec![0.0; params],
            v: vec![0.0; params],
            t: 0,
        }
    }

    pub fn step(&mut self, w: &mut [f32], g: &[f32]) {
        const B1: f32 = 0.9;
        const B2: f32 = 0.999;
        const EPS: f32 = 1e-7;
        self.t += 1;
        let c1 = 1.0 - B1.powi(self.t);
        let c2 = 1.0 - B2.powi(self.t);
        let lr = self.lr;
        w.par_chunks_mut(4096)
            .zip(g.par_chunks(4096))
            .zip(self.m.par_chunks_mut(4096).zip(self.v.par_chunks_mut(4096)))
            .for_each(|((w, g), (m, v))| {
                for i in 0..w.len() {
                    m[i] = B1 * m[i] + (1.0 - B1) * g[i];
                    v[i] = B2 * v[i] + (1.0 - B2) * g[i] * g[i];
                    w[i] -= lr * (m[i] / c1) / ((v[i] / c2).sqrt() + EPS);
                }
            });
    }
}
