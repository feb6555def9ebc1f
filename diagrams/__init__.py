"""Built-in scenario files, installed as ``softarm_drake.diagrams`` (see
``softarm_drake/resources.py``). The YAML files are the data; this file only
makes the folder a package the build and ``importlib.resources`` can map."""
