"""Run records: :mod:`.format` (files, columns, reader, writer), :mod:`.recorder` (the
writer a run uses, recovery of a killed run's record) and :mod:`.summary` (statistics,
summary table, plots)."""
