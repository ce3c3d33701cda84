import sys
import types

import pytest

from plenoci_ns import compat


def test_old_gsplat_is_refused(monkeypatch):
    fake = types.ModuleType("gsplat")
    fake.__version__ = "1.4.0"
    monkeypatch.setitem(sys.modules, "gsplat", fake)
    with pytest.raises(RuntimeError, match="needs >= 1.5.2"):
        compat.require_gsplat()


def test_new_gsplat_is_accepted(monkeypatch):
    fake = types.ModuleType("gsplat")
    fake.__version__ = "1.5.3"
    monkeypatch.setitem(sys.modules, "gsplat", fake)
    assert compat.require_gsplat() is fake


def test_installed_gsplat_is_new_enough():
    gs = compat.require_gsplat()
    assert compat._parse(gs.__version__) >= (1, 5, 2)


def test_method_refuses_old_gsplat_at_import(monkeypatch):
    import importlib

    fake = types.ModuleType("gsplat")
    fake.__version__ = "1.4.0"
    monkeypatch.setitem(sys.modules, "gsplat", fake)
    monkeypatch.delitem(sys.modules, "plenoci_ns.splat.strategy", raising=False)
    with pytest.raises(RuntimeError, match="pip install --no-deps gsplat==1.5.3"):
        importlib.import_module("plenoci_ns.splat.strategy")
