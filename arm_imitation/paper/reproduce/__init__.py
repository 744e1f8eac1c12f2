"""The paper's reproduction: steps (subprocess commands), the report, the command line."""
