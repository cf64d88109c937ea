"""A simulated site's position-dependent range errors (the simulator's range_model.error_field)."""
import math

import numpy as np


class RangeErrorField:
    """Each anchor's slowly varying range error over the tag's place (multipath and antenna
    patterns the walls model does not make): a zero-mean Gaussian process over (x, y) with a
    squared-exponential covariance, sigma^2 exp(-|p - q|^2 / (2 length_scale^2)), drawn as a
    sum of `components` random cosines (random Fourier features: frequencies from
    N(0, I / length_scale^2), phases uniform), per anchor from (seed, the anchor's index), so
    that a site's field is the same in every run and bag. From the lab's
    range_model.error_field {sigma (m), length_scale (m), seed, components (default 64)};
    absent or sigma 0: no field (the random draws of the ranges do not change either)."""

    def __init__(self, spec, anchor_ids):
        self.sigma = float(spec.get("sigma", 0.0))
        self.length_scale = float(spec.get("length_scale", 1.0))
        if self.sigma < 0 or self.length_scale <= 0:
            raise ValueError("range_model.error_field: sigma must be >= 0 and length_scale > 0 (m)")
        n = int(spec.get("components", 64))
        seed = int(spec.get("seed", 0))
        self.terms = {}
        for index, anchor_id in enumerate(anchor_ids):
            rng = np.random.default_rng([seed, index, 11])
            self.terms[anchor_id] = (rng.normal(0.0, 1.0 / self.length_scale, size=(n, 2)),
                                     rng.uniform(0.0, 2.0 * math.pi, size=n))
        self.amplitude = self.sigma * math.sqrt(2.0 / n)

    def __call__(self, anchor_id, xy):
        """The anchor's range error (m) with the tag at xy ([2] or [N x 2])."""
        frequencies, phases = self.terms[anchor_id]
        return self.amplitude * np.cos(np.asarray(xy, float) @ frequencies.T + phases).sum(axis=-1)
