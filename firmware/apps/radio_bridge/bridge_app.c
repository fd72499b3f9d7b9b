/* The radio bridge's main (bridge.h): boot, then the loop for good. */
#include "bridge.h"

int main(void)
{
    bridge_boot();
    for (;;) bridge_poll();
}
