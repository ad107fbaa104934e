"""`nicag plugins list|validate`."""

from __future__ import annotations


def add_parser(sub) -> None:
    parser = sub.add_parser("plugins", help="list and validate installed plugins")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    listing = actions.add_parser("list", help="list plugins by group, without importing them")
    listing.add_argument("group", nargs="?", help="one group, e.g. hands or nicag.strategies")
    listing.set_defaults(run=run_list)
    check = actions.add_parser("validate", help="load every plugin and report the broken ones")
    check.add_argument("group", nargs="?", help="one group, e.g. hands or nicag.strategies (default: every group)")
    check.set_defaults(run=run_validate)


def _groups(group):
    from nicag import plugins

    return [plugins.resolve_group(group)] if group else sorted(plugins.groups())


def run_list(args) -> int:
    from nicag import plugins

    for group in _groups(args.group):
        infos = plugins.available(group)
        print(f"{group} ({len(infos)})")
        for info in infos:
            print(f"  {info.name:<20} {info.value:<40} {info.distribution}")
    return 0


def run_validate(args) -> int:
    from nicag import plugins

    reports = [r for g in _groups(args.group) for r in plugins.validate(g)]
    for report in reports:
        status = "ok    " if report.ok else "BROKEN"
        print(f"{status} {report.info.group:<18} {report.info.name:<20} {report.info.distribution}")
        if not report.ok:
            print(f"       {report.error}")
    broken = sum(not r.ok for r in reports)
    print(f"{len(reports) - broken} ok, {broken} broken")
    return 1 if broken else 0
