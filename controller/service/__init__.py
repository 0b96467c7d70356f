"""The controller service: the control API over HTTP (``hobsync serve``)."""
