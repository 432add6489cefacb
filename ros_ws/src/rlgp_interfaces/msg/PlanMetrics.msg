# Seconds, metres and counts of one planning run (the paper's Sec. V metrics and their parts).
float64 planning_time
float64 symbolic_time
float64 switch_time
float64 path_time
float64 base_path_length
uint32 num_steps
float64 cost
uint32 nodes_expanded
uint32 replans
