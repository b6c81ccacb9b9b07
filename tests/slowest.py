"""Read the JUnit XML files of tests/all.sh's phases: print the N slowest tests over all of them, then one closing line
with the counts of every phase together ("all: N passed, N failed, N skipped"; JUnit counts an xfail as skipped).

    python tests/slowest.py [--top N] REPORT.xml ...

A test's time is pytest's: its setup, call and teardown together. xfailed tests count as skipped, as JUnit has it.
"""

import argparse
import sys
import xml.etree.ElementTree as ET


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", help="the JUnit XML files pytest --junitxml wrote")
    parser.add_argument("--top", type=int, default=20, help="how many of the slowest tests to print")
    args = parser.parse_args(argv)
    cases, counts, xfailed = [], {"passed": 0, "failed": 0, "skipped": 0}, 0
    for report in args.reports:
        try:
            root = ET.parse(report).getroot()
        except (OSError, ET.ParseError) as e:
            print(f"slowest.py: error: cannot read {report}: {e}", file=sys.stderr)
            return 2
        for case in root.iter("testcase"):
            name = f"{case.get('classname', '').replace('.', '/')}.py::{case.get('name')}"
            cases.append((float(case.get("time", 0.0)), name))
            if case.find("failure") is not None or case.find("error") is not None:
                counts["failed"] += 1
            elif case.find("skipped") is not None:
                counts["skipped"] += 1
                xfailed += case.find("skipped").get("type") == "pytest.xfail"
            else:
                counts["passed"] += 1
    cases.sort(reverse=True)
    print(f"the {min(args.top, len(cases))} slowest of {len(cases)} tests (setup, call and teardown):")
    for seconds, name in cases[: args.top]:
        print(f"{seconds:9.2f}s  {name}")
    print(f"{xfailed} of the skipped are expected failures (xfail), as pytest's own summaries above say")
    print(f"all: {counts['passed']} passed, {counts['failed']} failed, {counts['skipped']} skipped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
