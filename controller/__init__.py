"""hobsync's controller: profiles, kinematics, runtime, records and the command line.

=================  ==================================================================
package            what
=================  ==================================================================
``kinematics/``    the pure kinematics core (no I/O, no clock): Theorem A/A', the exact
                   gearbox, Sec. 5 shop calculations, the setup sheet
``config/``        profiles as validated data, the job's plan, job-vs-machine rules
``runtime/``       engine, machine, coupling, monitors, sequence, stop, the runner
``record/``        run records: format, recorder, summary
``inspect/``       the virtual gear inspection of a record
``cli/``           the ``hobsync`` command line, one module per command
``bench/``         benchmarks (``python -m hobsync.controller.bench``)
=================  ==================================================================

``python -m hobsync.controller`` runs the command line.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hobsync")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0+unknown"
