"""vaplan's Dask worker plugins (:mod:`vaplan.parallel` loads them when it starts or joins a
cluster, so a run without Dask never imports ``distributed``)."""

from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin as _PluginBase

from vaplan.parallel import _BUILD, _PAYLOADS, Shared, warm_up


class WarmUp(_PluginBase):
    """Dask worker plugin: :func:`warm_up` once when a worker (or a restarted one) starts."""

    idempotent = True
    name = "vaplan-warm-up"

    def setup(self, worker=None) -> None:
        warm_up()


class _Install(_PluginBase):
    """Worker plugin carrying one :class:`Shared`: the scheduler sends it to every worker once,
    including workers that join or restart later; removed again when the sweep ends."""

    idempotent = True

    def __init__(self, shared: Shared):
        self.shared = shared
        self.name = f"vaplan-shared-{shared.key}"

    def setup(self, worker=None) -> None:
        with _BUILD:
            _PAYLOADS[self.shared.key] = self.shared

    def teardown(self, worker=None) -> None:
        with _BUILD:
            _PAYLOADS.pop(self.shared.key, None)


class _DieWithParent(_PluginBase):
    """Dask worker plugin of the local process clusters: a worker ends when the process that
    started the cluster dies, even by ``kill -9`` (:func:`vaplan._process.die_with_parent`), so a
    killed ``vaplan simulate --workers N`` leaves no orphans. Workers of a cluster the user
    started (``--scheduler``) are not its children and are left alone."""

    idempotent = True
    name = "vaplan-die-with-parent"

    def __init__(self, parent_pid: int):
        self.parent_pid = parent_pid

    def setup(self, worker=None) -> None:
        import os

        if os.getppid() == self.parent_pid:
            from vaplan._process import die_with_parent

            die_with_parent(self.parent_pid)
