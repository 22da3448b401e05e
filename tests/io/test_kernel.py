"""kinesync.io.kernel: every numba kernel of kinesync is cached under one stamp over all the
kernel modules, so a changed helper recompiles the kernels that inline it."""

from __future__ import annotations

import importlib
from pathlib import Path

from numba.core.registry import CPUDispatcher

from kinesync.io import kernel

IO = Path(kernel.__file__).parent


def test_every_module_with_kernels_is_in_the_stamp() -> None:
    using = {p.name for p in IO.glob("*.py")
             if "from kinesync.io.kernel import" in p.read_text(encoding="utf-8")}
    assert using and using | {"kernel.py"} == set(kernel.KERNEL_MODULES)


def test_every_kernel_carries_the_stamp_of_all_modules() -> None:
    stamp = kernel.source_stamp()
    assert [s[0] for s in stamp] == list(kernel.KERNEL_MODULES)
    seen = 0
    for name in kernel.KERNEL_MODULES:
        mod = importlib.import_module(f"kinesync.io.{name.removesuffix('.py')}")
        for obj in vars(mod).values():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mod.__name__:
                assert obj._cache._cache_file._source_stamp == stamp, obj.py_func.__qualname__
                seen += 1
    assert seen >= 20  # the OBJ, PLY, BVH and number kernels


def test_the_stamp_moves_with_any_module(tmp_path, monkeypatch) -> None:
    for name in kernel.KERNEL_MODULES:
        (tmp_path / name).write_text("# a module\n")
    monkeypatch.setattr(kernel, "_HERE", tmp_path)
    before = kernel.source_stamp()
    (tmp_path / "float_text.py").write_text("# a module, changed\n")
    assert kernel.source_stamp() != before
