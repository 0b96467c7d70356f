"""Profiles as validated data.

* :mod:`.collector`: the one :class:`~.collector.Collector` of problems and its wording;
  also used by the drive-profile loaders of the protocol packages.
* :mod:`.keys`: the declared keys of every gear, hob, machine and job table.
* :mod:`.loader`: built-in names, relative paths, ``extends`` chains and cycles.
* :mod:`.model`: the validated profiles as frozen dataclasses.
* :mod:`.profiles`: ``load_gear`` / ``load_hob`` / ``load_machine`` / ``load_job`` /
  ``check_file``.
* :mod:`.plan`: where a job puts the machine's axes (positions, speeds, ramps).
* :mod:`.rules`: machine rules and job-vs-machine rules, as problems.
* :mod:`.describe`: the README key tables, generated from :mod:`.keys`.
* :mod:`.schema`: the JSON Schemas of the profiles, generated from :mod:`.keys` and the
  drivers' declared layouts.

This package's ``__init__`` imports nothing, so that a protocol package may import
:mod:`.collector` alone.
"""
