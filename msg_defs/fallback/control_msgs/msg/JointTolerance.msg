# SI: rad or m, per s, per s^2
string name
float64 position
float64 velocity
float64 acceleration
