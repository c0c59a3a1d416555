"""The console's HTTP and WebSocket routes, one router per page or job.

- :mod:`~vaplan.web.routers.tasks`: ``/``, ``/api/info`` and ``/api/tasks/...`` (the Plan page);
- :mod:`~vaplan.web.routers.run`: ``/api/run/...`` (the Run page, :class:`vaplan.web.run_controller.RunController`);
- :mod:`~vaplan.web.routers.data`: ``/api/data/...`` (the Data page, :mod:`vaplan.web.dataview`);
- :mod:`~vaplan.web.routers.ws`: ``/ws`` (push and what-if re-plans);
- :mod:`~vaplan.web.routers.teleop`: the picking cell's teleop widget (mounted under ``/cell``).

Each route finds the shared state as ``request.app.state.console`` (:func:`vaplan.web._http.console_of`).
"""
