"""Opens a sweep's results.parquet with pyarrow, as a user's notebook would, and checks it
against the JSON case rows: python3 check_parquet.py results.parquet cases.json"""
import json
import sys

import pyarrow.parquet as pq

table = pq.read_table(sys.argv[1]).to_pylist()
cases = json.load(open(sys.argv[2]))
assert len(table) == len(cases), (len(table), len(cases))
for row, case in zip(table, cases):
    assert row["case_id"] == case["id"]
    assert row["scene_hash"] == case["scene_hash"]
    assert row["status"] == case["status"]
    for name, value in case["params"].items():
        assert row[name] == value, (name, row[name], value)
    for name, value in (case["metrics"] or {}).items():
        assert row["metrics." + name] == value, (name, row["metrics." + name], value)
    for name, value in (case["cost"] or {}).items():
        assert row["cost." + name] == value, (name, row["cost." + name], value)
print(f"pyarrow read {len(table)} rows that agree with the JSON")
