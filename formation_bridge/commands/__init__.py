"""The command line: one parser, and the ``sim`` and ``fly`` runs it starts."""
