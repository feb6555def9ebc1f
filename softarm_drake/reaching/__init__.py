"""The paper's control test [XU22 §3.3]: repeated reaching trials from home to a
target with the learning memory carried over. The task, its input checks,
knowledge-database seeding, summary, trajectory CSV and figures
(``docs/control.md``)."""
