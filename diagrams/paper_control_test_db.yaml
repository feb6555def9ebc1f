# The paper's control test with the experiential knowledge database [XU22
# §3.2]: trial 1 already starts with the learnt feedforward of the knowledge
# point nearest the target. Build the database first:
#   python -m softarm_drake.knowledge build            # -> out/knowledge.kdb
name: paper_control_test_db
knowledge_file: out/knowledge.kdb
task:
  trials: 3
