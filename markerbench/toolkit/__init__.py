"""markerbench.toolkit: the public helper API for plugin authors.

Building blocks a detector plugin may use instead of writing its own; each is
documented with its array shapes and follows markerbench's coordinate convention,
(x, y) in pixels with the origin at the centre of the top-left pixel.

- :func:`saddle_refine`: refine X-corner seeds (a batch of patches, one seed each, or
  many seeds per image) to the saddle point of a locally fitted quadratic.
- :func:`saddle_refine_points`: the same for many seeds in one image (a frame).
- :func:`gaussian_smooth`: the separable Gaussian blur the refiner uses, for a stack.
- :func:`render_batch` and :class:`MarkerParams`: the exact box-filter renderer of the
  synthetic datasets, for plugins that render their own test or training markers.
"""

from markerbench.datasets.synthetic.geometry import MarkerParams
from markerbench.datasets.synthetic.render import render_batch
from markerbench.toolkit.saddle import SaddleResult, gaussian_smooth, saddle_refine, saddle_refine_points

__all__ = ["MarkerParams", "SaddleResult", "gaussian_smooth", "render_batch", "saddle_refine", "saddle_refine_points"]
