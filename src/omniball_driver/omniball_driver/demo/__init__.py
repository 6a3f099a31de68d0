"""What the demo drives and records: its track bookkeeping and the slip floors."""
