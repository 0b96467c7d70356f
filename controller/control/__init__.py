"""The operator's controller: one state machine and one control API for the command line,
the HMIs and the hosts (:mod:`.controller`), its states and legal commands
(:mod:`.state`) and its status snapshot (:mod:`.status`).  Transports (the HTTP service,
panels, LinuxCNC) call :class:`~.controller.MachineController`; none of them holds state of
its own.  docs/control.md has the state diagram and the API."""
