"""fslab.render: Mitsuba 3 scenes of refractive interfaces over a backlit dot pattern.

Mitsuba is imported lazily (on the first render), through :mod:`fslab.render.backend`,
which picks the variant and the libLLVM for Dr.Jit's CPU backend.

The public names load lazily (``lazy_loader``; the list is ``__init__.pyi``): importing
the package costs nothing, and each name imports its own module on first use, so
``import fslab.render.<module>`` loads that module and what it imports, no more.
"""

import lazy_loader as lazy

__getattr__, __dir__, __all__ = lazy.attach_stub(__name__, __file__)
