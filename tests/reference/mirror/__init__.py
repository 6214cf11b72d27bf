"""An independent PyTorch implementation of the whole DMIO / IGEV network (spec §2–§17, §20, §22),
used to write the network fixtures that the Rust implementation in ``src/dmio/`` is checked
against. See README.md.

Importing the package puts ``tests/reference`` on ``sys.path`` so that the layer mirrors
(``layers_basic``, ``layers_attention``, ``layers_blocks``, ``layers_recurrent``) and
``fixture_lib`` / ``layer_lib`` can be imported by their top-level names, as they import each other.
"""

import sys
from pathlib import Path

_REFERENCE = str(Path(__file__).resolve().parents[1])
if _REFERENCE not in sys.path:
    sys.path.insert(0, _REFERENCE)
