"""fslab.reconstruct: the displacement engines (PIV, fast checkerboard demodulation, optical
flow), FS-SS, Stereo-PIV-SS and scoring against the exact surface.

Never imports Mitsuba: everything works from images and a run manifest, so it
serves real camera images as well as rendered ones.

The public names load lazily (``lazy_loader``; the list is ``__init__.pyi``): importing
the package costs nothing, and each name imports its own module on first use, so
``import fslab.reconstruct.<module>`` loads that module and what it imports, no more.
"""

import lazy_loader as lazy

__getattr__, __dir__, __all__ = lazy.attach_stub(__name__, __file__)
