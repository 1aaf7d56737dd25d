"""The research studies: the simulator's scenarios replayed through rollcan on the three
reference vehicles and judged against the truth (docs/results.md, docs/adaptation.md,
docs/roads.md). Not used by the gateway or the offline tools; `scripts/reproduce-*` run
them and tests/studies/ pins their figures.

- accuracy: the paper's study, every scenario, vehicle file and sensor set
  (accuracy_checks: its targets, accuracy_report: its tables);
- adaptation: the online roll-model adaptation and the state file;
- load: a loaded car against a data sheet that is off;
- roads: the tilted roads (bank, grade);
- pool: the studies' worker processes.
"""
