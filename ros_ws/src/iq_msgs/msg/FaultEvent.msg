# Ground truth published by the simulator: the case being run and what happens in it.
# stamp: time of the event on the stream's time base.
std_msgs/Header header
string run_id            # the run this message belongs to: a consumer ignores other runs' messages

uint8 event
uint8 EVENT_CASE_START=0
uint8 EVENT_FAULT_INCEPTION=1
uint8 EVENT_BREAKER_OPEN=2
uint8 EVENT_BREAKER_CLOSE=3
uint8 EVENT_CASE_END=4
uint8 EVENT_TRIP_COMMAND=5
uint8 EVENT_DATA_END=6      # a replay reached the end of its data: a case still open is incomplete

string case_id
string source_kind        # "SG", "GFM1", "GFM2"
string fault_type         # "ABCG", "AG", "BC", "BCG", "ABC", "none"
float64 m_f               # fault distance from the relay, per unit of line length
float64 r_f_ohm           # fault resistance per phase
float64 inception_deg     # point-on-wave of v_a at inception
float64 sample_rate_hz    # of the stream the sample counters below count

uint64 inception_sample   # sample counter of the fault inception (valid once the fault is applied)
builtin_interfaces/Time inception_stamp

uint64 sample             # sample counter of this event
string poles              # breaker events: the poles concerned, e.g. "ABC" or "A"
string relay_id           # trip-command events: the relay whose trip was acted on
