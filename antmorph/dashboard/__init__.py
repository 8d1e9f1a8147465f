"""``antmorph dashboard``: a read-only web view of one database's runs, studies and Table 1.

Its own floor between the library face (:mod:`antmorph.api`, which it reads through) and the
command line (:mod:`antmorph.cli.dashboard` starts it): :mod:`.reads` turns the database into
plain values, :mod:`.app` serves them as pages and live JSON, :mod:`.server` binds and runs
it. docs/dashboard.md says why it is built this way.
"""
