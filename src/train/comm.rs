//! The processes of a training run: which one this is, and the few collective operations the shared loop
//! ([`super::common`]) needs to train one model over several of them (data parallelism over MPI).
//!
//! [`SingleProcess`] is the default and has no native dependency; [`Mpi`] (cargo feature `mpi`, the `mpi`
//! crate over the system's MPI library) is what `mpirun -np N phasewise train ...` and `srun` give.
//!
//! The operations are the ones a reduction in a fixed order is built from, not an `MPI_Allreduce`: an MPI
//! library may add the ranks' buffers in any order (and its choice depends on the message size and the rank
//! count), while the loop needs every rank to add the shards' gradients in shard order, so that a run's
//! weights do not depend on how shards are spread over ranks (see `common`, "Several processes").

/// A group of processes that train one model, each holding every weight. Every rank calls each operation in
/// the same order with arguments of agreeing sizes (the loop guarantees it: every rank runs the same steps).
pub trait Comm {
    /// This process, `0..size()`. Rank 0 writes the checkpoints, the loss log and the progress.
    fn rank(&self) -> usize;
    /// Number of processes.
    fn size(&self) -> usize;
    /// Every rank's `send`, in rank order (lengths may differ between ranks).
    fn all_gather_bytes(&self, send: &[u8]) -> Vec<Vec<u8>>;
    /// All-to-all: `send` holds `send_counts[k]` floats for rank `k`, in rank order; `recv` gets
    /// `recv_counts[j]` floats from rank `j`, in rank order.
    fn all_to_all_f32(&self, send: &[f32], send_counts: &[usize], recv: &mut [f32], recv_counts: &[usize]);
    /// Every rank's `send` (`counts[rank]` floats) into `recv`, in rank order.
    fn all_gather_f32(&self, send: &[f32], recv: &mut [f32], counts: &[usize]);
    /// Wait until every rank is here.
    fn barrier(&self);
}

/// One process: every operation is a copy.
#[derive(Clone, Copy, Debug, Default)]
pub struct SingleProcess;

impl Comm for SingleProcess {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn all_gather_bytes(&self, send: &[u8]) -> Vec<Vec<u8>> {
        vec![send.to_vec()]
    }
    fn all_to_all_f32(&self, send: &[f32], _send_counts: &[usize], recv: &mut [f32], _recv_counts: &[usize]) {
        recv.copy_from_slice(send);
    }
    fn all_gather_f32(&self, send: &[f32], recv: &mut [f32], _counts: &[usize]) {
        recv.copy_from_slice(send);
    }
    fn barrier(&self) {}
}

/// How many processes the launcher started, from the variables Open MPI's `mpirun`, MPICH / Intel MPI (PMI)
/// and Slurm's `srun` set in each process's environment; `None` when none is set (a plain start).
pub fn launched_ranks() -> Option<usize> {
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "SLURM_STEP_NUM_TASKS"]
        .iter()
        .find_map(|v| std::env::var(v).ok()?.trim().parse::<usize>().ok())
}

/// Whether this build can train over MPI (the cargo feature `mpi`).
pub const MPI_BUILT: bool = cfg!(feature = "mpi");

#[cfg(feature = "mpi")]
pub use self::mpi_comm::Mpi;

#[cfg(feature = "mpi")]
mod mpi_comm {
    use mpi::datatype::{Partition, PartitionMut};
    use mpi::environment::Universe;
    use mpi::topology::{Communicator, SimpleCommunicator};
    use mpi::traits::*;
    use mpi::Count;

    /// `MPI_COMM_WORLD` of an initialised MPI. Dropping it finalises MPI, so it lives as long as the run.
    pub struct Mpi {
        world: SimpleCommunicator,
        // Field order: the communicator goes before the universe whose drop calls MPI_Finalize.
        _universe: Universe,
    }

    impl std::fmt::Debug for Mpi {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("Mpi").field("rank", &self.world.rank()).field("size", &self.world.size()).finish()
        }
    }

    /// MPI counts and displacements are C ints; a gradient of over 2^31 floats per message does not fit.
    fn counts_and_displs(counts: &[usize]) -> (Vec<Count>, Vec<Count>) {
        let c: Vec<Count> =
            counts.iter().map(|&n| Count::try_from(n).expect("an MPI message of more than 2^31 floats")).collect();
        let d: Vec<Count> = c
            .iter()
            .scan(0 as Count, |acc, &n| {
                let at = *acc;
                *acc += n;
                Some(at)
            })
            .collect();
        (c, d)
    }

    impl Mpi {
        /// Initialise MPI. Only this thread calls MPI (`MPI_THREAD_FUNNELED`): the loop's worker threads compute,
        /// and the reduction runs on the thread that called [`super::super::common::train_with`].
        pub fn init() -> Result<Self, String> {
            let (universe, _) = mpi::initialize_with_threading(mpi::Threading::Funneled).ok_or(
                "MPI was already initialised in this process (or could not be); start phasewise once per process",
            )?;
            Ok(Mpi { world: universe.world(), _universe: universe })
        }

        /// End every process of the job (`MPI_Abort`): what a rank that cannot go on calls, so that the others,
        /// which would wait in the next collective for ever, stop too.
        pub fn abort(&self, code: i32) -> ! {
            self.world.abort(code)
        }

        /// The host this rank runs on (for messages).
        pub fn host(&self) -> String {
            mpi::environment::processor_name().unwrap_or_else(|_| "?".into())
        }
    }

    impl super::Comm for Mpi {
        fn rank(&self) -> usize {
            self.world.rank() as usize
        }
        fn size(&self) -> usize {
            self.world.size() as usize
        }
        fn all_gather_bytes(&self, send: &[u8]) -> Vec<Vec<u8>> {
            let n = self.size();
            let len = Count::try_from(send.len()).expect("a message of more than 2^31 bytes");
            let mut lens = vec![0 as Count; n];
            self.world.all_gather_into(&len, &mut lens[..]);
            let sizes: Vec<usize> = lens.iter().map(|&l| l as usize).collect();
            let (c, d) = counts_and_displs(&sizes);
            let mut all = vec![0u8; sizes.iter().sum()];
            {
                let mut part = PartitionMut::new(&mut all[..], c, &d[..]);
                self.world.all_gather_varcount_into(send, &mut part);
            }
            let mut out = Vec::with_capacity(n);
            let mut at = 0;
            for s in sizes {
                out.push(all[at..at + s].to_vec());
                at += s;
            }
            out
        }
        fn all_to_all_f32(&self, send: &[f32], send_counts: &[usize], recv: &mut [f32], recv_counts: &[usize]) {
            let (sc, sd) = counts_and_displs(send_counts);
            let (rc, rd) = counts_and_displs(recv_counts);
            let s = Partition::new(send, sc, &sd[..]);
            let mut r = PartitionMut::new(recv, rc, &rd[..]);
            self.world.all_to_all_varcount_into(&s, &mut r);
        }
        fn all_gather_f32(&self, send: &[f32], recv: &mut [f32], counts: &[usize]) {
            let (c, d) = counts_and_displs(counts);
            let mut r = PartitionMut::new(recv, c, &d[..]);
            self.world.all_gather_varcount_into(send, &mut r);
        }
        fn barrier(&self) {
            self.world.barrier();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_process_gathers_its_own() {
        let c = SingleProcess;
        assert_eq!(c.all_gather_bytes(b"abc"), vec![b"abc".to_vec()]);
        let mut r = [0.0; 3];
        c.all_to_all_f32(&[1.0, 2.0, 3.0], &[3], &mut r, &[3]);
        assert_eq!(r, [1.0, 2.0, 3.0]);
    }
}
