"""Co-simulation master, scenarios and the ``nmtf`` command line."""
