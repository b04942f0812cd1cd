# A relay element's internal quantities, one message per received batch, for
# plots and recordings. Values are those at the batch's last sample.
# stamp: time of that sample on the stream's time base.
std_msgs/Header header
string run_id            # the run this message belongs to: a consumer ignores other runs' messages

string relay_id
string element_kind       # "td21" or "quad"
string[] elements         # the elements this relay decides with, e.g. ["quad.zone1", "quad.zone2"]
float64[] reach_m         # each element's reach as set, per unit of line length (order of elements):
                          # the comparison logger judges the element's cases against it
float64[] delay_s         # each element's time delay as set (s; 0: instantaneous)
string criterion          # TD21: the published criterion, "time" or "threshold"
uint64 sample             # the sample the values belong to
string[] loops            # loop names, the order of every array below

# TD21 (empty for the quadrilateral): V, V, V·s
float64[] psi_op
float64[] psi_rst
float64[] running_sum

# Quadrilateral (empty for TD21): apparent impedance per loop, Ω
float64[] r_ohm
float64[] x_ohm

bool blocked              # the element is blocked by bad input and cannot trip
string blocked_reason
bool window_expired       # TD21: the incremental-quantity memory no longer holds pre-fault data
