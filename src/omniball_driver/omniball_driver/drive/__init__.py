"""One drive as the master sees it: link, configuration, dictionary, CiA 402 stepping, units."""
