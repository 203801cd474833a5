# server/ is filled by the daemon issue.
