"""activetrack's operator side: the viser dashboard and the ``activetrack`` command line."""
