"""The task as a dm_control environment (suite style): the arm's :mod:`.physics` with named
readouts, the writing :mod:`.task` in the evaluation scenarios, and :mod:`.suite` (``load``,
``evaluate``), so any policy function runs through the standard ``dm_env`` interface (the ``env`` extra:
``pip install -e '.[env]'``)."""
