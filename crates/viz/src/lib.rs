//! Pictures of what an agent did: top-down trajectory maps and HTML reports.
