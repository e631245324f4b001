/*
 * Self-test of the C test toolchain (unity_lite, the pio envs, simavr_run).
 * Uses only Unity API names, so it also runs under the real Unity.
 * Deliberately independent of sim_c.
 */
#include <stdint.h>

#include "unity.h"

static volatile int32_t counter;

void setUp(void) { counter = 41; }

void tearDown(void) {}

static void test_integers(void)
{
    counter++;
    TEST_ASSERT_EQUAL_INT(42, counter);
    TEST_ASSERT_EQUAL_INT32(-70000L, (int32_t)counter - 70042L);
    TEST_ASSERT_EQUAL_UINT32(4000000000UL, (uint32_t)4000000000UL);
    TEST_ASSERT_EQUAL(7, 3 + 4);
    TEST_ASSERT_LESS_THAN(43, counter);
    TEST_ASSERT_GREATER_THAN(41, counter);
    TEST_ASSERT_LESS_OR_EQUAL(42, counter);
    TEST_ASSERT_GREATER_OR_EQUAL(42, counter);
    TEST_ASSERT_TRUE(counter == 42);
    TEST_ASSERT_FALSE(counter == 0);
    TEST_ASSERT(counter > 0);
    TEST_ASSERT_MESSAGE(counter != 0, "counter is set by setUp");
    TEST_ASSERT_TRUE_MESSAGE(1, "always true");
}

static void test_floats(void)
{
    volatile float x = 0.1f;
    volatile double y = 1.0 / 3.0;
    float sum = 0.0f;
    int i;
    for (i = 0; i < 10; i++) {
        sum += x;
    }
    TEST_ASSERT_FLOAT_WITHIN(1e-5f, 1.0f, sum);
    TEST_ASSERT_EQUAL_FLOAT(1.0f, sum);
    TEST_ASSERT_DOUBLE_WITHIN(1e-6, 0.333333, y);
}

static void test_setup_runs_before_each_test(void)
{
    TEST_ASSERT_EQUAL_INT(41, counter);
    TEST_MESSAGE("setUp ran");
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_integers);
    RUN_TEST(test_floats);
    RUN_TEST(test_setup_runs_before_each_test);
    return UNITY_END();
}
