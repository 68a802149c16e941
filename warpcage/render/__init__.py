"""Pictures of a model and its cage, for ``warpcage render`` and the scripts: numpy only, no display.

Not imported by ``import warpcage``: the core package needs none of it.

- :mod:`warpcage.render.raster`: the camera (:class:`Camera`, :func:`fit_camera`) and the software
  rasteriser (:func:`render`);
- :mod:`warpcage.render.png`: a minimal PNG writer (:func:`write_png`, :func:`png_bytes`).

>>> from warpcage.render import fit_camera, render, write_png
>>> camera = fit_camera(np.concatenate([model_V, cage_V]), 800, 600)
>>> write_png("picture.png", render((model_V, model_F), (cage_V, cage_F), camera))
"""

from .png import png_bytes, write_png
from .raster import Camera, axis_vector, fit_camera, look_rotation, render

__all__ = ["Camera", "axis_vector", "fit_camera", "look_rotation", "render", "png_bytes", "write_png"]
