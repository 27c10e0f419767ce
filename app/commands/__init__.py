"""The command line: `shatterbox run | record | batch | app` (cli.py parses, run/record/batch do),
each a function of parsed arguments returning an exit code."""
