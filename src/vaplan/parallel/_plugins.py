"""The Dask worker plugins (this module imports ``distributed``; the rest of the package does so
only when a cluster is used)."""

from __future__ import annotations

import hashlib

from distributed import Nanny
from distributed.diagnostics.plugin import WorkerPlugin

from vaplan.parallel import _shared, _warm

__all__ = ["WarmUp", "Install", "DieWithParent", "LeanNanny"]


class WarmUp(WorkerPlugin):
    """Dask worker plugin: the warm-ups registered in the client (``names``, default: all of this
    process's) registered and run on each worker when the plugin is added and when a worker
    (re)starts, before the worker takes a job.

    Parameters
    ----------
    names : iterable of str or None, default None
        Warm-ups as ``module:function`` (:func:`vaplan.parallel.registered`).
    """

    idempotent = True

    def __init__(self, names=None):
        self.names = tuple(_warm.registered() if names is None else names)
        digest = hashlib.blake2b("\n".join(self.names).encode(), digest_size=6).hexdigest()
        self.name = f"vaplan-warm-up-{digest}"

    def setup(self, worker=None) -> None:
        _warm.import_warmups(self.names)
        _warm.warm_up()


class Install(WorkerPlugin):
    """Worker plugin carrying one :class:`~vaplan.parallel.Shared`: the scheduler sends it to every
    worker once, including workers that join or restart later; removed again when the sweep ends."""

    idempotent = True

    def __init__(self, shared: _shared.Shared):
        self.shared = shared
        self.name = f"vaplan-shared-{shared.key}"

    def setup(self, worker=None) -> None:
        _shared.install(self.shared)

    def teardown(self, worker=None) -> None:
        _shared.uninstall(self.shared.key)


class DieWithParent(WorkerPlugin):
    """Worker plugin of the local process clusters: a worker ends when the process that started the
    cluster dies, even by ``kill -9`` (:func:`vaplan._process.die_with_parent`), so a killed
    ``vaplan simulate --workers N`` leaves no orphans. Workers of a cluster the user started
    (``--scheduler``) are not its children and are left alone."""

    idempotent = True
    name = "vaplan-die-with-parent"

    def __init__(self, parent_pid: int):
        self.parent_pid = parent_pid

    def setup(self, worker=None) -> None:
        import os

        if os.getppid() == self.parent_pid:
            from vaplan._process import die_with_parent

            die_with_parent(self.parent_pid)


class LeanNanny(Nanny):
    """The local process clusters' nanny: its worker gets :data:`~vaplan.parallel.LEAN`'s Dask
    settings and environment, also when it spawns the worker after the settings are restored
    here (the workers start in the background, see :func:`vaplan.parallel.imap`'s ``start``)."""

    def __init__(self, *args, **kwargs):
        import copy

        import dask

        from vaplan.parallel._cluster import LEAN

        with dask.config.set(LEAN):
            super().__init__(*args, **kwargs)
            # a shallow merge of the global settings: copied, or restoring them would undo LEAN
            self.config = copy.deepcopy(self.config)
