"""Demonstrations on disk: the typed record (demo), ROS 2 MCAP schema, CDR, writer, reader and scan,
excitation episodes (augment), one demo's recording (recorder), many in parallel (recording) and the
recording summary (summary)."""
