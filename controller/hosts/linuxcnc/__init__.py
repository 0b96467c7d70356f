"""LinuxCNC integration (docs/linuxcnc.md).

* :mod:`.component`: the ``hobsync`` userspace HAL component (``hobsync hal``, started by
  ``loadusr -Wn hobsync hobsync hal ...``): HAL pins on one
  :class:`~hobsync.controller.control.controller.MachineController`, edges for commands,
  levels for state, ``estop-ok`` and a host watchdog.
* :mod:`.pins`: the pins, the ``state`` and ``fault-code`` codes, and the ``hobsync_egb``
  parameters of a job's exact gearbox (import-light: no ``hal``).
* :mod:`.jobs`: the job list (``--jobs`` / ``--job-list``), validated before anything opens.
* ``config/``: the sample configuration (``hobsync-sim.hal``, ``hobsync-sim.ini``) and the
  realtime coupling component ``hobsync_egb.comp`` (built with ``halcompile``).

LinuxCNC's ``hal`` module is imported only by :func:`.component.run_component`.
"""
