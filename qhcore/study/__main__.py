"""``python -m qhcore.study``: regenerate ``static_scenes/studies/study.schema.json``."""

from qhcore.study.model import write_json_schema

write_json_schema()
