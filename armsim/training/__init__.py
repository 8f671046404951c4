"""What fits or tunes: the plant fitted to a record, controllers' gains tuned, networks
trained. Imports the plant core (``armsim``) and the control laws (``controllers``) directly;
the experiment layer (``armsim.experiments``) imports this one."""
