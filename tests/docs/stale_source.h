// A source fixture for scripts/check_docs.py --source (test_check_docs.py): BAD lines are
// reported, OK lines are not.
// BAD: the sinusoids of SPEC §2.
// BAD: see ../shared/SPEC.md for the layout.
// BAD: timings in docs/PERFORMANCE.md.
// OK: the metrics of docs/EVALUATION.md.
// OK: the spectrum (SPECTRUM) is not a citation.
