"""Test aid: in a worker that ``launch`` started (``SPLITINFER_PARENT`` set), ``import torch``
first waits ``SPLITINFER_TEST_SLOW_IMPORT_S`` seconds, like an import on a heavily loaded host.

Only on ``sys.path`` (as ``sitecustomize``) for tests that put this folder on PYTHONPATH.
"""
import os
import sys
import time

_DELAY = float(os.environ.get("SPLITINFER_TEST_SLOW_IMPORT_S") or 0)


class _SlowTorch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch":
            sys.meta_path.remove(self)
            time.sleep(_DELAY)
        return None  # the real finders import it


if _DELAY > 0 and os.environ.get("SPLITINFER_PARENT"):
    sys.meta_path.insert(0, _SlowTorch())
