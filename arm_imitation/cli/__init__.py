"""The three commands of the pipeline (the top layer: nothing in the package imports it).

``record-demos`` (:mod:`.record_demos`), ``train-policy`` (:mod:`.train_policy`) and
``rollout-policy`` (:mod:`.rollout_policy`); each module parses its options and calls the library.
"""
