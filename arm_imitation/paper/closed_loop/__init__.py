"""Closed-loop study: record → train → roll out over shapes × variants × methods × seeds × folds
(study), its report (report), figures (figures) and command line (run)."""
