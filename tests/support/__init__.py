"""What tests share besides fixtures: helpers importable as ``support.*`` (pytest's
``pythonpath`` puts ``tests/`` first), so that no test loads another file by path."""
