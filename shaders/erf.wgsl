// erf.wgsl — erf by Abramowitz & Stegun 7.1.26 (|error| ≤ 1.5e-7): WGSL has
// no erf, and PyTorch's nn.GELU() is the exact erf form, not the tanh
// approximation. Shared by the GEMM epilogue and the activation backward.

fn erf_approx(x: f32) -> f32 {
    let z = abs(x);
    let t = 1.0 / (1.0 + 0.3275911 * z);
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    return sign(x) * (1.0 - poly * exp(-z * z));
}

