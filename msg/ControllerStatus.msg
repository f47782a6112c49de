# Status of npe_controller, published once per control tick on npe/status.
std_msgs/Header header
# id of the controller that produced this tick's command: 0 = intermediate linear MPC,
# >= 1 = id of the table element whose affine law was applied, -1 = baseline controller
int32 active_id
uint32 table_size
bool nlp_running
# timings of this tick [ms]; 0 where the component did not run in this tick
float64 query_ms
float64 intermediate_ms
float64 control_step_ms
# timings of the last worker job [ms]
float64 nlp_ms
float64 local_qp_ms
float64 add_element_ms
uint64 deadline_misses
